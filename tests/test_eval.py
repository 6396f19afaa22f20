"""Evaluation: the paper's success criterion and metrics, scenarios, and the CLI."""

import dataclasses
import io
import json

import jax
import numpy as np
import pytest

from dhal_jax import criteria
from dhal_jax import eval as ev
from dhal_jax import sim2sim
from dhal_jax.cli import nominal, parse_command, parse_env_overrides
from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.randomization import nominal_dr
from dhal_jax.rollout import cached_env, run_episodes, run_rollout
from rollout_fakes import fresh_params, ideal_episode, save_fake_checkpoint, small_learner_config

KEYS = {"success_rate", "episodes", "mean_distance", "glide_feet_on_board_frac",
        "push_vel_tracking_error", "falls", "mode_alignment"}
SECONDS = 1.0


def test_ideal_episode_succeeds():
    initial, rec = ideal_episode()
    s = ev.summarize(initial, rec)
    assert s["success_rate"] == 1.0 and s["falls"] == 0 and s["episodes"] == 1
    assert s["outcomes"] == "1" and s["success_ci95"][0] < 1.0 == s["success_ci95"][1]
    assert s["fall_causes"] == dict.fromkeys(ev.FALL_CAUSES, 0)
    assert s["mean_board_cycles"] == 1.0
    np.testing.assert_allclose(s["mean_distance"], 6.0 * 199 / 200, rtol=1e-5)   # last step is the reset
    assert s["glide_feet_on_board_frac"] == 1.0
    np.testing.assert_allclose(s["push_vel_tracking_error"], 0.3, rtol=1e-5)
    assert s["push_foot_off_board_frac"] == 1.0
    assert s["mode_alignment"] == 1.0 and s["dominant_glide_mode"] == 2
    assert s["glide_mode_by_support"] == {"deck": 1.0, "ground": 0.0, "air": 0.0}
    assert s["detachments"] == 0 and s["abrupt_motions"] == 0
    assert s["detachment_causes"] == dict.fromkeys(criteria.DETACHMENT, 0)
    assert s["abrupt_causes"] == dict.fromkeys(criteria.ABRUPT, 0)
    assert s["failed_conditions"] == dict.fromkeys(ev.SUCCESS_CONDITIONS, 0)


def _failed(initial, rec) -> set:
    """The success conditions that the one episode of ``rec`` fails."""
    return {c for c, n in ev.summarize(initial, rec)["failed_conditions"].items() if n}


def test_outcomes_keep_the_episode_order():
    (i_ok, r_ok), (i_short, r_short) = ideal_episode(), ideal_episode(distance=4.0)
    initial = {k: np.concatenate([i_short[k], i_ok[k]]) for k in i_ok}
    rec = {k: np.concatenate([r_short[k], r_ok[k]]) for k in r_ok}
    s = ev.summarize(initial, rec)
    assert s["outcomes"] == "01" and s["success_rate"] == 0.5
    assert s["success_ci95"][0] < 0.5 < s["success_ci95"][1]


def test_each_success_condition_is_required():
    initial, rec = ideal_episode(distance=4.0)
    assert ev.summarize(initial, rec)["success_rate"] == 0.0          # < 5 m
    assert _failed(initial, rec) == {"distance"}
    initial, rec = ideal_episode()
    rec["foot_board_contact"][0, :, [0, 2]] = 1.0                      # never leaves the board
    assert ev.episode_metrics(initial, rec)["cycles"][0] == 0
    assert ev.summarize(initial, rec)["push_foot_off_board_frac"] == 0.0
    assert ev.summarize(initial, rec)["success_rate"] == 0.0
    assert _failed(initial, rec) == {"board_cycle"}
    initial, rec = ideal_episode()
    rec["deck_quat"][0, 120] = [np.cos(0.4), np.sin(0.4), 0.0, 0.0]    # deck rolled 0.8 rad
    s = ev.summarize(initial, rec)
    assert s["detachments"] == 1 and s["success_rate"] == 0.0 and _failed(initial, rec) == {"detachment"}
    assert s["detachment_causes"] == {**dict.fromkeys(criteria.DETACHMENT, 0), "board_tipped": 1}
    initial, rec = ideal_episode()
    rec["base_angvel"][0, 120] = [20.0, 0.0, 0.0]                      # a violent jerk
    s = ev.summarize(initial, rec)
    assert s["abrupt_motions"] == 1 and s["success_rate"] == 0.0 and _failed(initial, rec) == {"abrupt_motion"}
    assert s["abrupt_causes"] == {"angvel_spike": 1, "accel_spike": 0}
    initial, rec = ideal_episode()
    rec["done"][0, 180] = 1.0                                          # failure before timeout
    rec["failure_causes"][0, 180, ev.FALL_CAUSES.index("yaw_diff")] = 1.0
    rec["failure_causes"][0, 199, ev.FALL_CAUSES.index("trunk_tilt")] = 1.0   # a later episode's
    rec["base_pos"][0, 180:] = 0.0                                     # reset pose after it
    s = ev.summarize(initial, rec)
    assert s["falls"] == 1 and s["success_rate"] == 0.0 and _failed(initial, rec) == {"fall"}
    assert s["fall_causes"] == {"trunk_tilt": 0, "board_tilt": 0, "yaw_diff": 1, "physics_fault": 0}
    np.testing.assert_allclose(s["mean_distance"], 6.0 * 180 / 200, rtol=1e-5)


def test_rolling_back_and_forth_is_no_traversal():
    """The 5 m are the reach from the start: 12 m of path that never gets 2 m from the start
    (a board rolling up the foot of a ramp and back) fails the distance condition."""
    initial, rec = ideal_episode()
    x = 1.0 - np.cos(np.linspace(0.0, 6 * np.pi, rec["base_pos"].shape[1]))     # 0..2 m, three times
    rec["base_pos"][0, :, 0] = x
    rec["deck_pos"][0, :, 0] = x - criteria.DECK_CENTRE[0]
    s = ev.summarize(initial, rec)
    assert s["mean_distance"] > 11.0 and s["mean_reach"] == pytest.approx(2.0, abs=1e-3)
    assert _failed(initial, rec) == {"distance"} and s["success_rate"] == 0.0
    initial, rec = ideal_episode()
    np.testing.assert_allclose(ev.summarize(initial, rec)["mean_reach"], 6.0 * 199 / 200, rtol=1e-5)


def test_mode_alignment_counts_push_steps_in_the_glide_mode_as_wrong():
    initial, rec = ideal_episode()
    rec["mode"][0] = 2                                                  # one mode everywhere
    s = ev.summarize(initial, rec)
    assert s["mode_alignment_glide"] == 1.0 and s["mode_alignment_push"] == 0.0
    assert s["mode_alignment"] == pytest.approx(100 / 199)                # the done step is not counted
    assert s["glide_mode_by_support"] == {"deck": 1.0, "ground": 1.0, "air": 1.0}


def test_short_flicker_is_not_a_cycle():
    board = np.ones((100, 4))
    board[40:43, [0, 2]] = 0.0                                          # 3 steps < MIN_HOLD_STEPS
    assert ev.board_cycles(board) == 0
    board[40:60, [0, 2]] = 0.0
    assert ev.board_cycles(board) == 1


def test_scenario_configs():
    base = EnvConfig()
    ceramic = ev.scenario_config(base, "ceramic", 3.0, 2.5, (0.8, 0.1))
    assert ceramic.randomize == base.randomize and not ceramic.push_robots and ceramic.obs_noise
    assert not ev.scenario_config(nominal(base), "ceramic").randomize
    assert ceramic.cmd_vx_range == (0.8, 0.8) and ceramic.cmd_yaw_range == (0.1, 0.1)
    assert ceramic.cycle_period_s == 2.5 and ceramic.episode_steps == 150
    carpet = ev.scenario_config(base, "carpet")
    assert carpet.randomize and carpet.friction_range == (2.0, 2.0)
    assert carpet.rolling_force_range == (10.0, 10.0) and carpet.randomize_mass == base.randomize_mass
    nominal_carpet = ev.scenario_config(nominal(base), "carpet")   # only friction and rolling
    assert nominal_carpet.randomize and not nominal_carpet.randomize_mass
    assert carpet.rolling_friction and carpet.rolling_sign == -1.0
    assert ev.scenario_config(base, "disturbance").push_robots
    assert ev.scenario_config(base, "uneven").scene == "uneven"
    with pytest.raises(ConfigError, match="unknown scenario 'ice'"):
        ev.scenario_config(base, "ice")
    with pytest.raises(ConfigError, match="--command"):
        parse_command("1.0")


@pytest.fixture(scope="module")
def policy():
    cfg = small_learner_config()
    env = cached_env("skateboard", ev.scenario_config(EnvConfig(), "ceramic", SECONDS))
    return fresh_params(env.obs_spec, cfg), cfg


def test_evaluate_fresh_policy(policy):
    params, cfg = policy
    s = ev.evaluate(params, cfg, EnvConfig(), "ceramic", episodes=1, seed=0, seconds=SECONDS)
    assert KEYS <= set(s)
    assert s["episodes"] == 1 and 0.0 <= s["success_rate"] <= 1.0
    assert s["success_rate"] == 0.0            # 1 s is too short for a cycle and 5 m
    assert s["mean_distance"] >= 0.0 and s["falls"] in (0, 1)


def test_episodes_run_in_batches(policy):
    """run_episodes splits a large evaluation into equal rollouts with folded keys."""
    params, cfg = policy
    env = cached_env("skateboard", ev.scenario_config(EnvConfig(), "ceramic", SECONDS))
    key, steps = jax.random.PRNGKey(3), env.config.episode_steps
    reports = []
    initial, rec = run_episodes(env, params, cfg, key, 2, steps, max_batch=1,
                                progress=lambda done, total: reports.append((done, total)))
    assert reports == [(1, 2), (2, 2)]
    assert rec["base_pos"].shape[:2] == (2, steps) and initial["base_pos"].shape == (2, 3)
    for i in range(2):
        _, one = run_rollout(env, params, cfg, jax.random.fold_in(key, i), 1, steps)
        np.testing.assert_array_equal(rec["base_pos"][i], one["base_pos"][0])
    assert not np.array_equal(rec["base_pos"][0], rec["base_pos"][1])


def test_episode_progress_reports_count_and_eta(monkeypatch):
    clock = iter([0.0, 40.0, 50.0, 90.0, 95.0])        # start, then one reading per report
    monkeypatch.setattr(ev.time, "perf_counter", lambda: next(clock))
    lines = io.StringIO()
    progress = ev.EpisodeProgress("slope", interval=30.0, stream=lines)
    progress(10, 40)        # 40 s for the first batch (compile included): printed, ETA from it
    progress(20, 40)        # 10 s later: too soon for another line
    progress(30, 40)        # 40 s after the first line; two batches of 10 in 50 s timed
    progress(40, 40)        # done: the scenario's own summary line follows, no progress line
    assert lines.getvalue().splitlines() == ["slope: 10/40 episodes | 0m40s | ETA 2m00s",
                                             "slope: 30/40 episodes | 1m30s | ETA 0m25s"]


def test_cli_writes_json(policy, tmp_path, capsys):
    params, cfg = policy
    run = save_fake_checkpoint(tmp_path / "run", params, cfg)
    out = tmp_path / "eval.json"
    assert ev.main(["--checkpoint", str(run), "--scenario", "ceramic", "--episodes", "1",
                    "--seconds", str(SECONDS), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    assert captured.err.startswith("ceramic: 1 episodes in ")          # progress per scenario
    assert json.loads(out.read_text()) == printed
    assert set(printed) == {"ceramic"} and KEYS <= set(printed["ceramic"])
    assert printed["ceramic"]["seed"] == 0 and len(printed["ceramic"]["outcomes"]) == 1


@pytest.mark.parametrize("argv, message", [
    (["--checkpoint", "x", "--scenario", "ice"], "unknown scenario 'ice'"),
    (["--checkpoint", "/nonexistent/run"], "no such run or checkpoint"),
    (["--checkpoint", "x", "--command", "fast"], "--command"),
])
def test_cli_bad_input_is_one_line(argv, message, capsys):
    assert ev.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_env_overrides(policy, tmp_path, capsys):
    cfg = parse_env_overrides(["env.sim_dt=0.01", "env.decimation=2", "env.rewards.lin_vel=2"],
                                 EnvConfig())
    assert (cfg.sim_dt, cfg.decimation, cfg.rewards.lin_vel) == (0.01, 2, 2.0)
    assert cfg.control_dt == EnvConfig().control_dt
    run = save_fake_checkpoint(tmp_path / "run", *policy)
    for bad, message in ((["env.nope=1"], "unknown key 'nope'"),
                         (["learner.lr=1"], "only env.KEY=VALUE overrides"),
                         (["env.decimation=zero"], "decimation")):
        assert ev.main(["--checkpoint", str(run), "--scenario", "ceramic", *bad]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, err


def test_cli_corrupt_checkpoint(tmp_path, capsys):
    step = tmp_path / "run" / "checkpoints" / "1"
    (step / "meta").mkdir(parents=True)
    (step / "meta" / "metadata").write_text("{not json")
    assert ev.main(["--checkpoint", str(tmp_path / "run"), "--scenario", "ceramic"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_c_mujoco_frame_matches_mjx(policy):
    """The SimFrame read off mjData equals the MJX world's at the same reset keyframe."""

    params, cfg = policy
    env_cfg = ev.scenario_config(EnvConfig(), "ceramic", SECONDS)
    env = cached_env("skateboard", env_cfg)
    initial, _ = run_rollout(env, params, cfg, jax.random.PRNGKey(0), 1, env_cfg.episode_steps)
    world = sim2sim.CWorld(env_cfg)
    keys = [k for k in sim2sim.RESET_KEYS
            if np.allclose(world.model.key(k).qpos, initial["qpos"][0], atol=1e-5)]
    assert len(keys) == 1
    frame = world.reset(keys[0], nominal_dr(env_cfg))
    mjx_frame = jax.tree.map(lambda x: x[0], initial["sim"])
    for field in dataclasses.fields(frame):
        np.testing.assert_allclose(getattr(frame, field.name), getattr(mjx_frame, field.name),
                                   rtol=1e-3, atol=1e-3, err_msg=field.name)
    assert np.asarray(mjx_frame.wheel_ground_force).sum() > 10.0      # the forces compared are real


def test_sim2sim_agrees_with_mjx_eval(policy, tmp_path, capsys):

    params, cfg = policy
    mjx = ev.evaluate(params, cfg, EnvConfig(), "ceramic", episodes=1, seed=0, seconds=SECONDS)
    reports = []
    c = sim2sim.evaluate_c(params, cfg, EnvConfig(), "ceramic", episodes=1, seed=0, seconds=SECONDS,
                           progress=lambda done, total: reports.append((done, total)))
    assert KEYS <= set(c) and c["episodes"] == 1 and reports == [(1, 1)]
    assert c["falls"] == mjx["falls"]
    assert abs(c["mean_distance"] - mjx["mean_distance"]) < 0.05
    run = save_fake_checkpoint(tmp_path / "run", params, cfg)
    assert sim2sim.main(["--checkpoint", str(run), "--scenario", "ceramic", "--episodes", "1",
                         "--seconds", "0.2", "--seed", "3"]) == 0
    c_cli = json.loads(capsys.readouterr().out)["ceramic"]
    assert c_cli["seed"] == 3 and c_cli["simulator"].startswith("mujoco")
    assert sim2sim.main(["--checkpoint", str(run), "--scenario", "moon"]) == 2
    capsys.readouterr()
    for n in ("0", "-1"):        # used to end in a traceback (no episode to stack)
        assert sim2sim.main(["--checkpoint", str(run), "--scenario", "ceramic", "--episodes", n]) == 2
        assert capsys.readouterr().err == f"error: --episodes must be >= 1, got {n}\n"


def test_solver_niter_counts_each_substep(policy, tmp_path, capsys):
    """The C MuJoCo episode's solver iterations, one count per physics step after the first."""
    from dhal_jax.experiments import solver_niter
    s = solver_niter.niter_summary([1, 2, 4, 4], cap=4)
    assert s["histogram"] == [0, 1, 1, 0, 2] and s["mean"] == 2.75 and s["at_cap"] == 0.5
    assert s["batch_has_env_at_cap"]["4096"] == 1.0
    assert solver_niter.niter_summary([1, 3], cap=4)["batch_has_env_at_cap"]["8192"] == 0.0
    params, cfg = policy
    run = save_fake_checkpoint(tmp_path / "run", params, cfg)
    assert solver_niter.main(["--checkpoint", str(run), "--episodes", "1", "--seconds", "0.2"]) == 0
    out = json.loads(capsys.readouterr().out)["ceramic"]
    counts = out["solver_niter"]
    steps = round(0.2 / EnvConfig().control_dt) * EnvConfig().decimation
    falls = out["falls"]
    assert len(counts["histogram"]) == EnvConfig().solver_iterations + 1
    assert sum(counts["histogram"]) == counts["substeps"] and (falls or counts["substeps"] == steps - 1)
    assert 1.0 <= counts["mean"] <= EnvConfig().solver_iterations
    rows = out["constraints"]       # MJX: 15 contacts x 4 pyramid edges, 14 limited joints
    assert rows["mjx_rows"] == 15 * 4 + 14 and 0 < rows["rows_mean"] <= rows["rows_max"] <= rows["mjx_rows"]
    shares = rows["pair_contact_share"]
    assert shares and all(0.0 < v <= 1.0 for v in shares.values()) and "wheel_fl-floor" in shares
    c = solver_niter.constraint_summary([10, 30], {"a-b": 1, "c-d": 2}, mjx_rows=74)
    assert c["rows_mean"] == 20.0 and c["rows_max"] == 30 and list(c["pair_contact_share"]) == ["c-d", "a-b"]
    assert solver_niter.main(["--checkpoint", str(run), "--scenario", "moon"]) == 2


def test_eval_table_rows_and_bad_input(tmp_path, capsys):
    from dhal_jax.experiments import eval_table
    summary = dict(success_rate=0.5, episodes=2, mean_distance=6.25, falls=1, mode_alignment_glide=0.9,
                   mode_alignment_push=None)
    t4, t25 = tmp_path / "t4.json", tmp_path / "t25.json"
    t4.write_text(json.dumps({"ceramic": summary, "slope": {**summary, "success_rate": 0.0}}))
    t25.write_text(json.dumps({"ceramic": {**summary, "success_rate": 0.25}}))
    assert eval_table.main([str(t4), str(t25)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[0].count("|") == len(eval_table.COLUMNS) + 5
    assert lines[2].startswith("| ceramic | 100 % | 50 % | 25 % | 6.25 | - |")
    assert lines[3].startswith("| slope | 80 % | 0 % | - |")
    header, ceramic = lines[0].split(" | "), lines[2].split(" | ")
    assert ceramic[header.index("detached (tipped / wheels off / lifted / trunk far / off board)")] == "-"
    new = {**summary, "detachments": 2, "detachment_causes": {**dict.fromkeys(criteria.DETACHMENT, 0),
                                                              "board_tipped": 2, "off_board": 1},
           "abrupt_motions": 0, "abrupt_causes": dict.fromkeys(criteria.ABRUPT, 0)}
    t4.write_text(json.dumps({"step": new}))
    assert eval_table.main([str(t4)]) == 0
    header, step = (line.split(" | ") for line in capsys.readouterr().out.splitlines()[::2])
    assert step[header.index("detached (tipped / wheels off / lifted / trunk far / off board)")] == "2 (2 / 0 / 0 / 0 / 1)"
    assert step[header.index("abrupt motion (ang. vel. / accel.)")] == "0 (0 / 0)"
    (tmp_path / "bad.json").write_text("[1, 2]")
    assert eval_table.main([str(tmp_path / "bad.json")]) == 2
    assert capsys.readouterr().err.startswith("error: ") and eval_table.main([str(tmp_path / "x.json")]) == 2
    assert eval_table.main([str(t4), "--labels", "one"]) == 2 and eval_table.main(["--bogus"]) == 2
    assert all(line.startswith("error: ") for line in capsys.readouterr().err.splitlines())
