"""The Python package's envs: Gymnasium's and SB3's checkers, seeding, the vector env against single
envs, autoreset, bad input, recording and plots."""

from __future__ import annotations

import numpy as np
import pytest
import gymnasium as gym
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import gustpilot
from gustpilot import WaypointEnv, WaypointVectorEnv


def hover_action(env: WaypointEnv) -> np.ndarray:
    """MF: level at hover thrust (the middle of the thrust box is above it)."""
    low, high = env.action_space.low, env.action_space.high
    return np.array([0.0, 0.0, 0.5 * (low[2] + high[2])], dtype=np.float32)


def test_the_ids_are_registered_and_make_builds_both_envs():
    env = gym.make("gustpilot/Waypoint-v0", task="lb", scenario="paper-literal")
    assert isinstance(env.unwrapped, WaypointEnv)
    assert env.observation_space.shape == (276,)
    assert env.action_space.shape == (9,)
    venv = gym.make_vec("gustpilot/Waypoint-v0", num_envs=3, task="mf")
    assert isinstance(venv, WaypointVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (3, 114)
    assert venv.action_space.shape == (3, 3)
    env.close()
    venv.close()


@pytest.mark.parametrize("task", ["mf", "lb", "direct"])
def test_gymnasium_check_env_passes(task):
    env = gym.make("gustpilot/Waypoint-v0", task=task).unwrapped
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("task", ["mf", "lb", "direct"])
def test_sb3_check_env_passes(task):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(WaypointEnv(task=task), warn=True)
    # Only the advice SB3 gives every unbounded observation and unnormalised action box.
    for w in caught:
        text = str(w.message)
        assert "infinity" in text or "symmetric and normalized" in text or "normaliz" in text, text


def test_a_seed_gives_the_same_episodes_and_another_seed_others():
    def run(seed: int) -> list:
        env = WaypointEnv(task="mf")
        out = []
        obs, info = env.reset(seed=seed)
        out.append(info["target"].tolist())
        for _ in range(3):
            obs, info = env.reset()
            out.append(info["target"].tolist())
        for _ in range(40):
            obs, r, te, tr, _ = env.step(hover_action(env))
            out.append((obs.tobytes(), r, te, tr))
        return out

    assert run(7) == run(7)
    assert run(7)[:4] != run(8)[:4]


def test_the_eval_seed_flies_table_1s_episodes_in_order():
    info = gustpilot.scenario_info("lee-gust")
    specs = gustpilot.episode_set("lee-gust", n=3)
    env = WaypointEnv(task="mf", area="eval")
    _, first = env.reset(seed=info["eval_seed"])
    targets = [first["target"].tolist()] + [env.reset()[1]["target"].tolist() for _ in range(2)]
    assert targets == [list(t) for _, t, _ in specs]
    assert (env.d_reached, env.max_steps) == (info["d_reached"], info["eval_max_steps"])


def test_named_episodes_leave_the_stream_where_it_is():
    a, b = WaypointEnv(), WaypointEnv()
    a.reset(seed=3)
    b.reset(seed=3)
    a.reset(options={"target": [10.0, -12.0, 6.0], "gust_seed": 5})
    assert a.episode()["target"] == [10.0, -12.0, 6.0]
    assert a.reset()[1]["target"].tolist() == b.reset()[1]["target"].tolist()


def test_a_vector_env_steps_each_sub_env_as_a_single_env_with_seed_plus_i():
    n, steps = 4, 120
    venv = WaypointVectorEnv(num_envs=n, task="mf", max_steps=50, threads=2)
    assert venv.threads == 2
    singles = [WaypointEnv(task="mf", max_steps=50) for _ in range(n)]
    venv.single_action_space.seed(0)
    actions = [np.stack([venv.single_action_space.sample() for _ in range(n)]) for _ in range(steps)]
    obs, _ = venv.reset(seed=11)
    single_obs = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    pending = [False] * n
    episodes_ended = 0
    for a in actions:
        obs, rew, term, trunc, info = venv.step(a)
        for i, e in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this step resets sub-env i
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                pending[i] = False
            else:
                o, r, te, tr, _ = e.step(a[i])
                pending[i] = te or tr
                episodes_ended += te or tr
            np.testing.assert_array_equal(obs[i], o)
            assert (rew[i], term[i], trunc[i]) == (r, te, tr)
    assert episodes_ended >= n
    assert set(info) >= {"outcome", "_outcome", "distance", "is_success"}


def test_same_step_autoreset_returns_the_final_observation_in_info():
    venv = gym.make_vec(
        "gustpilot/Waypoint-v0", num_envs=2, max_steps=3, autoreset_mode=AutoresetMode.SAME_STEP
    )
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    single = WaypointEnv(max_steps=3)
    venv.reset(seed=5)
    single.reset(seed=5)
    a = np.stack([hover_action(single)] * 2)
    for k in range(3):
        obs, _, term, trunc, info = venv.step(a)
        o, *_ = single.step(a[0])
    assert trunc.all() and not term.any()
    np.testing.assert_array_equal(info["final_obs"][0], o)
    assert info["_final_obs"].all()
    assert (info["outcome"] == 3).all()
    # The returned observation is the next episode's first.
    np.testing.assert_array_equal(obs[0], single.reset()[0])


def test_reset_mask_resets_only_the_masked_envs():
    venv = WaypointVectorEnv(num_envs=3)
    venv.reset(seed=1)
    a = np.stack([venv.single_action_space.sample() for _ in range(3)])
    venv.step(a)
    venv.reset(options={"reset_mask": np.array([True, False, True])})
    assert [venv.episode(i)["steps"] for i in range(3)] == [0, 1, 0]


def test_bad_input_is_a_clear_exception():
    env = WaypointEnv(task="mf")
    with pytest.raises(gym.error.ResetNeeded):
        env.step(hover_action(env))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(TypeError, match="dtype"):
        env.step(np.array(["a", "b", "c"]))
    with pytest.raises(TypeError, match="dtype"):
        env.step(np.array([1 + 1j, 0, 0]))
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="not finite"):
            env.step(np.array([0.0, bad, 10.0]))
    # Nothing was applied: the episode is still at step 0 and goes on.
    assert env.episode()["steps"] == 0
    env.step(hover_action(env))
    assert env.episode()["steps"] == 1
    with pytest.raises(ValueError, match="unknown task"):
        WaypointEnv(task="pid")
    with pytest.raises(ValueError, match="neither a preset .* nor a readable file"):
        WaypointEnv(scenario="no-such-scenario")
    with pytest.raises(ValueError, match="unknown area"):
        WaypointEnv(area="moon")
    with pytest.raises(ValueError, match="d_reached"):
        WaypointEnv(d_reached=float("nan"))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"targets": [1, 2, 3]})
    venv = WaypointVectorEnv(num_envs=2)
    with pytest.raises(gustpilot.ResetNeeded):
        venv.step(np.zeros((2, 3)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not finite"):
        venv.step(np.array([[0.0, 0.0, 10.0], [np.nan, 0.0, 10.0]]))
    with pytest.raises(ValueError, match="autoreset_mode"):
        WaypointVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="num_envs"):
        WaypointVectorEnv(num_envs=0)


def test_a_step_after_the_end_needs_a_reset():
    env = WaypointEnv(max_steps=2)
    env.reset(seed=0)
    env.step(hover_action(env))
    *_, truncated, _ = env.step(hover_action(env))
    assert truncated
    with pytest.raises(gym.error.ResetNeeded):
        env.step(hover_action(env))
    env.reset()
    env.step(hover_action(env))


def test_a_broken_scenario_file_names_its_error(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("[task\nstart_altitude_m = 3\n")
    with pytest.raises(ValueError, match="broken.toml|TOML|toml"):
        WaypointEnv(scenario=str(bad))
    odd = tmp_path / "odd.toml"
    odd.write_text('base = "lee-gust"\n[task]\nagent_dt_s = -1.0\n')
    with pytest.raises(ValueError, match="agent_dt_s"):
        WaypointEnv(scenario=str(odd))


def test_a_recorded_trajectory_is_plotted(tmp_path):
    env = WaypointEnv(record=True, max_steps=30)
    env.reset(seed=2)
    done = False
    while not done:
        _, _, te, tr, _ = env.step(hover_action(env))
        done = te or tr
    assert len(env.trajectory) == 31
    assert env.trajectory[0]["wind"] is not None and len(env.trajectory[-1]["position"]) == 3
    svg = tmp_path / "traj.svg"
    env.plot_trajectory(str(svg))
    assert svg.read_text().startswith("<svg")


def test_field_names_cover_the_observation():
    for task, n in (("mf", 114), ("lb", 276), ("direct", 96)):
        env = WaypointEnv(task=task)
        names = env.field_names
        assert len(names) == n == len(set(names))
    assert WaypointEnv().field_names[:4] == ["last_roll@t", "last_pitch@t", "last_thrust@t", "roll@t"]
