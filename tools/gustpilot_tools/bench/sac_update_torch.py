"""Times one full SAC update in Python PyTorch, mirroring src/sac.rs (`Sac::graph`, `Sac::update_with`,
`Actor`, `Adam`) and benches/sac_update.rs, so updates/s can be compared with the Rust (tch) code.

One update = gather a batch of 256 (255 uniform indices + the newest, CER) from a filled 20,000-transition
replay with index_select, draw the policy noise with torch.randn, compute every loss with the parameters
from before the update, take one Adam step per network (lr 3e-4, PyTorch's default betas and eps), then
the Polyak step (tau 0.005) of the targets. Networks: MLPs 2 x 256, LeakyReLU(0.01), nn.Linear's init.
  original (default): policy, Q1, Q2, V and its target V; alpha 0.2 fixed.
  v2: policy, Q1, Q2 and their targets; alpha = exp(log_alpha) tuned towards -act_dim entropy.
Sizes: lb = 276 states, 9 actions; mf = 114 states, 3 actions; actions within [-1, 1].

Run (the machine should be otherwise idle; compare medians of interleaved runs):
  tools/bench/setup-torch-python.sh && .venv/bin/python -m gustpilot_tools.bench.sac_update_torch
  .venv/bin/python -m gustpilot_tools.bench.sac_update_torch --sizes lb --variants original --threads 2 --json out.json
  .venv/bin/python -m gustpilot_tools.bench.sac_update_torch --check --iters 5 --warmup 2   # quick correctness run
(.venv/bin/gustpilot-sac-update-torch is the same.)
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
import warnings
from collections.abc import Sequence
from typing import Any

warnings.filterwarnings("ignore", message="Failed to initialize NumPy")  # numpy is not needed
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch import nn  # noqa: E402

SIZES = {"lb": (276, 9), "mf": (114, 3)}
HIDDEN = (256, 256)
LR, GAMMA, TAU, ALPHA, POLICY_REG = 3e-4, 0.99, 0.005, 0.2, 1e-3
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
BATCH, CAPACITY = 256, 20_000


def mlp(inp: int, out: int | None = None) -> nn.Sequential:
    layers, d = [], inp
    for h in HIDDEN:
        layers += [nn.Linear(d, h), nn.LeakyReLU(0.01)]
        d = h
    if out is not None:
        layers.append(nn.Linear(d, out))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """The tanh-squashed Gaussian policy (src/sac.rs `Actor`, `squashed_log_prob`)."""

    def __init__(self, obs: int, act: int, low: Sequence[float], high: Sequence[float]) -> None:
        super().__init__()
        self.trunk = mlp(obs)
        self.mean, self.log_std = nn.Linear(HIDDEN[-1], act), nn.Linear(HIDDEN[-1], act)
        self.low = torch.tensor(low)
        self.scale = (torch.tensor(high) - self.low) * 0.5
        self.log_scale_sum = float(self.scale.log().sum())

    def sample(self, s: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        h = self.trunk(s)
        mean, log_std = self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        u = mean + log_std.exp() * eps
        z = (u - mean) / log_std.exp()
        gauss = -0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_1m_tanh2 = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))  # log(1 - tanh(u)^2)
        logp = (gauss - log_1m_tanh2).sum(-1) - self.log_scale_sum
        return self.low + (u.tanh() + 1.0) * self.scale, logp, mean, log_std


def polyak(src: nn.Module, target: nn.Module) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), src.parameters()):
            t.lerp_(s, TAU)


class Sac:
    def __init__(self, obs: int, act: int, variant: str) -> None:
        self.variant, self.act = variant, act
        self.actor = Actor(obs, act, [-1.0] * act, [1.0] * act)
        self.q = [mlp(obs + act, 1), mlp(obs + act, 1)]
        adam = lambda params: torch.optim.Adam(params, lr=LR)  # noqa: E731
        self.opt_pi = adam(self.actor.parameters())
        self.opt_q = [adam(q.parameters()) for q in self.q]
        if variant == "original":
            self.v = mlp(obs, 1)
            self.v_target = mlp(obs, 1)
            self.v_target.load_state_dict(self.v.state_dict())
            self.opt_v = adam(self.v.parameters())
        else:
            self.q_target = [mlp(obs + act, 1), mlp(obs + act, 1)]
            for t, q in zip(self.q_target, self.q):
                t.load_state_dict(q.state_dict())
            self.log_alpha = torch.tensor([math.log(ALPHA)], requires_grad=True)
            self.opt_alpha = adam([self.log_alpha])
            self.target_entropy = -float(act)

    def networks(self) -> dict[str, nn.Module]:
        nets = {"pi": self.actor, "q1": self.q[0], "q2": self.q[1]}
        if self.variant == "original":
            nets.update(v=self.v, v_target=self.v_target)
        else:
            nets.update(q1_target=self.q_target[0], q2_target=self.q_target[1])
        return nets

    def q_of(self, i: int, s: torch.Tensor, a: torch.Tensor, nets: Sequence[nn.Module] | None = None) -> torch.Tensor:
        return (nets or self.q)[i](torch.cat([s, a], 1))

    def update(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor, done: torch.Tensor
               ) -> dict[str, float]:
        """`Sac::update`: returns the losses before the step (read out as Rust does)."""
        eps = torch.randn(s.shape[0], self.act)
        alpha = ALPHA if self.variant == "original" else math.exp(self.log_alpha.item())
        with torch.no_grad():
            if self.variant == "original":
                next_value = self.v_target(s2)
            else:
                a2, logp2, _, _ = self.actor.sample(s2, torch.randn(s.shape[0], self.act))
                qt = [self.q_of(i, s2, a2, self.q_target) for i in (0, 1)]
                next_value = torch.minimum(qt[0], qt[1]) - alpha * logp2.unsqueeze(1)
            y = r + GAMMA * (1.0 - done) * next_value
        j_q = [0.5 * (self.q_of(i, s, a) - y).pow(2).mean() for i in (0, 1)]
        a_pi, logp, mean, log_std = self.actor.sample(s, eps)
        min_q = torch.minimum(self.q_of(0, s, a_pi), self.q_of(1, s, a_pi))
        logp = logp.unsqueeze(1)
        reg = POLICY_REG * (mean.pow(2).mean() + log_std.pow(2).mean())
        j_pi = (alpha * logp - min_q).mean() + reg
        log_pi = logp.mean().item()
        if self.variant == "original":
            j_other = 0.5 * (self.v(s) - (min_q - alpha * logp).detach()).pow(2).mean()
        else:
            squashed = logp.detach() + self.actor.log_scale_sum  # log pi of the [-1, 1]^n action
            j_other = -(self.log_alpha * (squashed + self.target_entropy)).mean()
        losses = dict(pi=j_pi.item(), q1=j_q[0].item(), q2=j_q[1].item(), log_pi=log_pi, alpha=alpha)
        losses["v" if self.variant == "original" else "alpha_loss"] = j_other.item()
        # J_pi's gradient with respect to the policy only (no Q weight gradients on that path).
        params = list(self.actor.parameters())
        for p, g in zip(params, torch.autograd.grad(j_pi, params)):
            p.grad = g
        for o in self.opt_q:
            o.zero_grad()
        j_q[0].backward()
        j_q[1].backward()
        self.opt_pi.step()
        self.opt_q[0].step()
        self.opt_q[1].step()
        if self.variant == "original":
            self.opt_v.zero_grad()
            j_other.backward()
            self.opt_v.step()
            polyak(self.v, self.v_target)
        else:
            self.opt_alpha.zero_grad()
            j_other.backward()
            self.opt_alpha.step()
            polyak(self.q[0], self.q_target[0])
            polyak(self.q[1], self.q_target[1])
        return losses


def filled_replay(obs: int, act: int) -> tuple[torch.Tensor, ...]:
    """benches/sac_update.rs `filled`: deterministic synthetic transitions, float32."""
    k = torch.arange(CAPACITY, dtype=torch.float32).unsqueeze(1)
    s = ((k * 7 + torch.arange(obs, dtype=torch.float32)) * 0.013).sin()
    a = ((k + torch.arange(act, dtype=torch.float32)) * 0.31).cos() * 0.9
    r = (k * 0.1).sin()
    done = (torch.arange(CAPACITY) % 100 == 0).float().unsqueeze(1)
    return s, a, r, s.clone(), done


def batch(replay: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """255 uniform indices plus the newest (CER), gathered with index_select."""
    idx = torch.cat([torch.randint(CAPACITY, (BATCH - 1,)), torch.tensor([CAPACITY - 1])])
    return [t.index_select(0, idx) for t in replay]


def check(size: str, variant: str) -> None:
    """The log-prob matches one built from torch.distributions.Normal and log1p(-tanh^2); one update
    changes every network (and log_alpha) and its losses are finite."""
    obs, act = SIZES[size]
    torch.manual_seed(0)
    sac, replay = Sac(obs, act, variant), filled_replay(obs, act)
    s = batch(replay)[0]
    eps = torch.randn(BATCH, act)
    with torch.no_grad():
        a, logp, mean, log_std = sac.actor.sample(s, eps)
        u = mean + log_std.exp() * eps
        gauss = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1)
        ref = gauss - torch.log1p(-u.tanh().pow(2)).sum(-1) - sac.actor.log_scale_sum
        assert torch.allclose(logp, ref, atol=1e-3), (logp - ref).abs().max()
    before = {n: [p.detach().clone() for p in net.parameters()] for n, net in sac.networks().items()}
    alpha_before = sac.log_alpha.item() if variant == "v2" else None
    losses = sac.update(*batch(replay))
    assert all(math.isfinite(v) for v in losses.values()), losses
    for n, net in sac.networks().items():
        assert any((p != q).any() for p, q in zip(net.parameters(), before[n])), f"{n} did not change"
    if variant == "v2":
        assert sac.log_alpha.item() != alpha_before, "log_alpha did not change"
    shown = ", ".join(f"{k} {v:.4g}" for k, v in losses.items())
    print(f"check {size} {variant}: ok, every network changed, losses finite: {shown}")


def bench(size: str, variant: str, threads: int, iters: int, warmup: int) -> dict[str, Any]:
    obs, act = SIZES[size]
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    sac, replay = Sac(obs, act, variant), filled_replay(obs, act)
    times, cpu = [], []
    for i in range(warmup + iters):
        t0, c0 = time.perf_counter(), time.thread_time()
        losses = sac.update(*batch(replay))
        dt, dc = time.perf_counter() - t0, time.thread_time() - c0
        if i >= warmup:
            times.append(dt * 1e3)
            cpu.append(dc * 1e3)
    assert all(math.isfinite(v) for v in losses.values()), losses
    mean, median = statistics.fmean(times), statistics.median(times)
    print(f"sac_update torch {size} {variant} {threads}t: {mean:.2f} ms/update ({1e3 / mean:.1f} updates/s), "
          f"median {median:.2f}, thread CPU median {statistics.median(cpu):.2f}, n={iters}", flush=True)
    return dict(size=size, obs=obs, act=act, variant=variant, threads=threads, iters=iters, warmup=warmup,
                mean_ms=mean, median_ms=median, cpu_median_ms=statistics.median(cpu), updates_per_s=1e3 / mean, torch=torch.__version__)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", choices=list(SIZES), default=list(SIZES))
    ap.add_argument("--variants", nargs="+", choices=["original", "v2"], default=["original", "v2"])
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--json", help="write the results here (a list of dicts)")
    ap.add_argument("--check", action="store_true", help="first check one update of each size and variant")
    args = ap.parse_args()
    if args.iters < 1:
        ap.error("--iters must be >= 1")
    print(f"torch {torch.__version__}")
    print(torch.__config__.parallel_info().rstrip(), flush=True)
    if args.check:
        for size in args.sizes:
            for variant in args.variants:
                check(size, variant)
    results = [bench(size, variant, t, args.iters, args.warmup)
               for size in args.sizes for variant in args.variants for t in args.threads]
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
