#!/usr/bin/env bash
# The long training runs of issue 6, across sessions: start (or resume) them in the background, see
# where they are, stop them at an episode boundary with a checkpoint, and publish what they give
# (shipped policies, training snapshots, Table 1). Run from the repository root.
#
#   tools/training-runs.sh start   [SEED]   # resume runs/train-{lb,mf}-s<SEED> (or start them), 1 torch thread each
#   tools/training-runs.sh status  [SEED]   # steps, episodes, last-100 success, last periodic evaluation
#   tools/training-runs.sh stop    [SEED]   # SIGTERM: each run checkpoints at its next episode end, then exits
#   tools/training-runs.sh snapshot [SEED]  # copy each stopped run's small files to results/training (no evaluation)
#   tools/training-runs.sh stop-at TIME [SEED]  # stop cleanly at TIME (anything `date -d` reads, e.g. 21:00),
#                                           # then snapshot, from a detached watcher: a safety net before a
#                                           # session ends (runs/ is git-ignored and a new session's checkout
#                                           # lacks it: only what is in results/training carries over)
#   tools/training-runs.sh publish [SEED]   # seed 0: export policies/{lb,mf}.safetensors, snapshot, Table 1 (and of the best checkpoints)
#                                           # (+ over MAVLink, ablations); seed N: snapshot and
#                                           # results/seeds/table1-X-sN; both: results/seeds.md
#
# CONTROLLERS="mf" (default "lb mf") limits a command to some controllers, e.g. to start seed 1 of one
# controller while another run finishes.
# VARIANTS (default "lb-carry-until-failure"; lb-carry is paused since the fifth training session,
# add it to resume it) names variant runs that start, status, stop and publish also handle, where
# their folder exists in runs/ or results/training/: runs/train-lb-X-sN is
# LB with `--lb-taus X` (carry: the taus carry over between episodes; carry-until-failure: the same,
# back to nominal after a failed episode). Start one the first time with
#   gustpilot train --controller lb --lb-taus carry --out runs/train-lb-carry-s0 --threads 1 --quiet
# `publish` snapshots it and puts it on Table 1's episodes (results/table1-lb-X, results/lb-X-eval.md);
# the shipped policies stay lb and mf.
# `start` copies results/training/train-X-sN to runs/ when runs/ lacks it (the resume then begins with
# an empty replay buffer: docs/training.md). Logs go to runs/train-X-sN.log.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:?usage: tools/training-runs.sh start|status|stop|stop-at TIME|publish [SEED]}
if [[ "$cmd" == stop-at ]]; then
    at=${2:?usage: tools/training-runs.sh stop-at TIME [SEED]}
    shift
fi
seed=${2:-0}
bin=target/release/gustpilot
read -r -a controllers <<<"${CONTROLLERS:-lb mf}"   # CONTROLLERS=mf tools/training-runs.sh start 1: only these

# The LB ablation table of POLICY into OUT (Markdown): examples/ablate.rs on Table 1's episodes and
# on the training area, at the 1 m and the 2 m radius.
ablation() {
    local policy=$1 out=$2
    {
        echo "# LB ablation: $policy with some axes' tau increments dropped"
        echo
        echo "Made by \`tools/training-runs.sh publish\` ($(date -u +%F); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores)."
        for args in "paper" "paper 2" "config/scenario.training-area.toml" "config/scenario.training-area.toml 2"; do
            echo
            echo "\`cargo run --release --example ablate -- $policy 500 2 $args\`"
            echo
            # shellcheck disable=SC2086 # the scenario and the radius are two words
            target/release/examples/ablate "$policy" 500 2 $args
        done
    } >"$out.tmp" && mv "$out.tmp" "$out"
}

# A run's name is a controller (lb, mf) or a variant (lb-carry): its folder is runs/train-NAME-sSEED.
pids_of() { pgrep -f "gustpilot train --controller ${1%%-*} .*--out runs/train-$1-s$seed( |$)" || true; }
# The runs start, status and stop handle: the controllers, then the variants of those that exist.
runs_of() {
    local v
    printf '%s\n' "${controllers[@]}"
    for v in ${VARIANTS-lb-carry-until-failure}; do
        [[ " ${controllers[*]} " == *" ${v%%-*} "* ]] || continue
        [[ -d runs/train-$v-s$seed || -d results/training/train-$v-s$seed ]] && echo "$v"
    done
    return 0
}

# Snapshots runs/train-NAME-sSEED (tools/snapshot-training.sh) where it has a checkpoint and is not
# running; otherwise fails, printing its second argument (why nothing was done) where the run is still running.
snapshot_if_stopped() {
    local run=runs/train-$1-s$seed
    [[ -f "$run/checkpoint.json" ]] || return 1
    if [[ -n "$(pids_of "$1")" ]]; then
        echo "$run is still running: $2" >&2
        return 1
    fi
    tools/snapshot-training.sh "$run"
}

case "$cmd" in
start)
    cargo build --release --features train
    for c in $(runs_of); do
        run=runs/train-$c-s$seed
        if [[ -n "$(pids_of "$c")" ]]; then
            echo "$run: already running"
            continue
        fi
        args=(train --controller "${c%%-*}" --out "$run" --seed "$seed" --threads 1 --quiet)
        [[ "$c" == *-* ]] && args+=(--lb-taus "${c#*-}")   # lb-carry: --lb-taus carry
        if [[ ! -d "$run" && -d "results/training/train-$c-s$seed" ]]; then
            mkdir -p runs && cp -r "results/training/train-$c-s$seed" "$run"
        fi
        [[ -f "$run/checkpoint.json" ]] && args+=(--resume)
        setsid nohup "$bin" "${args[@]}" >>"$run.log" 2>&1 </dev/null &
        echo "$run: started (${args[*]}), log $run.log"
    done
    ;;
status)
    for c in $(runs_of); do
        run=runs/train-$c-s$seed
        [[ -f "$run/episodes.csv" ]] || { echo "$run: no run"; continue; }
        state=$([[ -n "$(pids_of "$c")" ]] && echo running || echo stopped)
        python3 - "$run" "$state" <<'EOF'
import csv, datetime, os, re, sys
run, state = sys.argv[1], sys.argv[2]
rows = list(csv.DictReader(open(f"{run}/episodes.csv")))
last = rows[-100:]
ok = sum(r["outcome"] == "success" for r in last)
ev = list(csv.DictReader(open(f"{run}/eval.csv")))
e = f"last evaluation at {ev[-1]['step']}: {100 * float(ev[-1]['success']):.0f}%" if ev else "no evaluation yet"
step = rows[-1]["step"] if rows else 0
print(f"{run}: {state}, step {step}, {len(rows)} episodes, last 100: {ok}% success, "
      f"radius {rows[-1]['d_reached'] if rows else '-'} m; {e}")
# Speed of the current process: the log's step-stamped lines since its last start or resume.
marks = []
if state == "running" and os.path.exists(f"{run}.log"):
    for line in open(f"{run}.log", errors="replace"):
        line = re.sub(r"\x1b\[[0-9;]*m", "", line)
        m = re.match(r"(\S+Z) .*gustpilot::train: (resuming|starting|checkpoint|periodic evaluation) step=(\d+)", line)
        if m:
            if m.group(2) in ("resuming", "starting"):
                marks = []
            t = datetime.datetime.fromisoformat(m.group(1).replace("Z", "+00:00"))
            marks.append((t, int(m.group(3))))
if len(marks) >= 2:
    (t0, s0), (t1, s1) = marks[0], marks[-1]
    rate = (s1 - s0) / max((t1 - t0).total_seconds(), 1e-9)
    json_total = None
    try:
        import json
        json_total = json.load(open(f"{run}/config.json"))["train"]["steps"]
    except (OSError, ValueError, KeyError):
        pass
    eta = f", {(json_total - int(step)) / rate / 3600:.1f} h to {json_total:,} steps" if json_total and rate > 0 else ""
    print(f"  {rate:.1f} steps/s since step {s0:,}{eta}")
EOF
    done
    ;;
stop)
    for c in $(runs_of); do
        for p in $(pids_of "$c"); do kill -TERM "$p"; done
    done
    for c in $(runs_of); do
        while [[ -n "$(pids_of "$c")" ]]; do sleep 2; done
        [[ -f "runs/train-$c-s$seed/checkpoint.json" ]] || { echo "runs/train-$c-s$seed: no run"; continue; }
        echo "runs/train-$c-s$seed: stopped at step $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "runs/train-$c-s$seed/checkpoint.json")"
    done
    ;;
snapshot)
    for c in $(runs_of); do snapshot_if_stopped "$c" "not snapshotted" || true; done
    ;;
stop-at)
    when=$(date -d "$at" +%s) || { echo "cannot read the time '$at'" >&2; exit 2; }
    wait_s=$((when - $(date +%s)))
    ((wait_s > 0)) || { echo "$at is not in the future" >&2; exit 2; }
    setsid nohup bash -c "sleep $wait_s && '$0' stop $seed && exec '$0' snapshot $seed" >>runs/stop-at.log 2>&1 </dev/null &
    echo "runs of seed $seed will stop at $(date -d "@$when" '+%F %T') (in ${wait_s} s); log runs/stop-at.log"
    ;;
publish)
    for c in "${controllers[@]}"; do
        [[ -z "$(pids_of "$c")" ]] || { echo "runs/train-$c-s$seed is still running: stop it first" >&2; exit 1; }
    done
    cargo build --release --features train --bin gustpilot --example ablate --example carry_eval
    if ((seed != 0)); then
        # Another seed: snapshot it and put its policy on Table 1's episodes; the shipped policies
        # and results/table1 stay seed 0's.
        for c in "${controllers[@]}"; do
            tools/snapshot-training.sh "runs/train-$c-s$seed"
            "$bin" eval --controllers "$c" --policy "$c=results/training/train-$c-s$seed/policy.safetensors" \
                --out "results/seeds/table1-$c-s$seed"
        done
        python3 tools/seeds-table.py
        exit 0
    fi
    for c in "${controllers[@]}"; do
        "$bin" export --run "runs/train-$c-s$seed" --out "policies/$c.safetensors"
        tools/snapshot-training.sh "runs/train-$c-s$seed"
    done
    "$bin" eval --controllers pid,lb,mf --out results/table1
    # The best periodic-evaluation policies (chosen on the periodic evaluation's own episodes,
    # seed 7, not on Table 1's): SB3's EvalCallback best_model, on Table 1's episodes.
    best=()
    for c in "${controllers[@]}"; do
        b=results/training/train-$c-s$seed/best.safetensors
        [[ -f "$b" ]] && best+=("$c=$b")
    done
    if ((${#best[@]})); then
        "$bin" eval --controllers "$(IFS=,; echo "${best[*]%%=*}")" --policy "$(IFS=,; echo "${best[*]}")" \
            --out results/table1-best
    fi
    "$bin" eval --controllers pid,lb,mf --scenario config/scenario.training-area.toml --out results/training-area
    "$bin" eval --controllers lb --over-mavlink --out results/table1-lb-over-mavlink
    ablation policies/lb.safetensors results/lb-ablation.md
    legacy=results/training/train-lb-s$seed-legacy/policy.safetensors
    if [[ -f "$legacy" ]]; then
        # The first LB run (action-space entropy, docs/training.md), on the same episodes.
        "$bin" eval --controllers lb --policy "lb=$legacy" --out results/table1-lb-legacy
        ablation "$legacy" results/lb-legacy-ablation.md
    fi
    for v in ${VARIANTS-lb-carry-until-failure}; do
        run=runs/train-$v-s$seed
        # An LB variant whose taus carry over from one episode to the next (lb_taus = "${v#lb-}").
        snapshot_if_stopped "$v" "its snapshot and Table 1 row are not refreshed" || continue
        "$bin" eval --controllers lb --policy "lb=results/training/train-$v-s$seed/policy.safetensors" \
            --out "results/table1-$v"
        # From nominal and from the run's own taus, at the 1 m and the 3 m radius.
        {
            echo "# The LB policy of \`$run\` (lb_taus = \"${v#lb-}\") from two starting points (\`examples/carry_eval.rs\`)"
            echo
            echo "Made by \`tools/training-runs.sh publish\` ($(date -u +%F); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores)."
            for args in "paper 1" "paper 3" "config/scenario.training-area.toml 1" "config/scenario.training-area.toml 3"; do
                echo
                echo "\`cargo run --release --example carry_eval -- results/training/train-$v-s$seed $args 500\`"
                echo
                # shellcheck disable=SC2086 # the scenario and the radius are two words
                target/release/examples/carry_eval "results/training/train-$v-s$seed" $args 500
            done
        } >"results/$v-eval.md.tmp" && mv "results/$v-eval.md.tmp" "results/$v-eval.md"
    done
    for c in lb; do
        if cmp -s <(cut -d, -f2- results/table1/episodes_$c.csv) <(cut -d, -f2- results/table1-lb-over-mavlink/episodes_$c.csv); then
            echo "over MAVLink: all episode rows of $c equal the in-process evaluation"
        else
            echo "over MAVLink: $c episode rows DIFFER from the in-process evaluation" >&2
        fi
    done
    python3 tools/seeds-table.py
    ;;
*)
    echo "unknown command $cmd" >&2
    exit 2
    ;;
esac
