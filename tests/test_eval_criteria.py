"""The detachment and abrupt-motion criteria of the eval's success (``dhal_jax.criteria``):
each one trips on a synthetic episode built to fail it and stays quiet on one just inside
what the shipped policy's normal rides do (no MJX: record dicts only)."""

import numpy as np
import pytest

from dhal_jax import criteria as cr
from dhal_jax.config_utils import ConfigError
from dhal_jax import eval as ev
from rollout_fakes import ideal_episode

C = cr.Criteria()
DT = 0.02


def _episode():
    return ideal_episode(length=500, distance=8.0, dt=DT)


def _steps(seconds: float) -> int:
    return cr.longer_than(seconds, DT)


def _quat(roll=0.0, pitch=0.0):
    """(w, x, y, z) of a pure roll or pitch."""
    return [np.cos((roll + pitch) / 2), np.sin(roll / 2), np.sin(pitch / 2), 0.0]


def _tipped(rec, roll=0.0, pitch=0.0, steps=1):
    rec["deck_quat"][0, 200:200 + steps] = _quat(roll, pitch)


def _wheels(rec, down, seconds):
    rec["wheel_contact"][0, 200:200 + _steps(seconds) - 1] = 0.0   # just shorter than ``seconds``...
    rec["wheel_contact"][0, 200:200 + _steps(seconds) - 1, :down] = 1.0


def _wheels_long(rec, down, seconds):
    rec["wheel_contact"][0, 200:200 + _steps(seconds)] = 0.0       # ...and just longer
    rec["wheel_contact"][0, 200:200 + _steps(seconds), :down] = 1.0


def _trunk_far(rec, distance):
    rec["deck_pos"][0, 200] = rec["base_pos"][0, 200] - cr.DECK_CENTRE - [0.0, 0.0, distance]


def _off_board(rec, seconds):
    rec["foot_board_contact"][0, 100:100 + seconds, [0, 2, 3]] = 0.0


def _angvel(rec, value):
    rec["base_angvel"][0, 200] = [0.0, value, 0.0]


def _accel(rec, value):
    rec["base_linvel"][0, 200:, 0] += value * DT


#: (criterion, change that must trip it, change just inside the rides that must not)
CASES = [
    ("board_tipped", lambda r: _tipped(r, roll=C.max_deck_tilt + 0.05),
     lambda r: _tipped(r, roll=0.5, steps=20)),                     # a kick's 0.51 rad, held 0.4 s
    ("board_tipped", lambda r: _tipped(r, pitch=-(C.max_deck_tilt + 0.05)),
     lambda r: _tipped(r, pitch=0.2, steps=300)),                   # the 10 degree slope
    ("wheels_off", lambda r: _wheels_long(r, 1, C.wheels_off_s),
     lambda r: _wheels(r, 1, C.wheels_off_s)),
    ("wheels_off", lambda r: _wheels_long(r, 1, C.wheels_off_s),
     lambda r: _wheels(r, 2, 5.0)),                                 # on two wheels: tilt's business
    ("board_lifted", lambda r: _wheels_long(r, 0, C.lift_s),
     lambda r: _wheels(r, 0, C.lift_s)),                            # a hop over the 1.5 cm step
    ("trunk_far", lambda r: _trunk_far(r, C.max_trunk_deck_distance + 0.01),
     lambda r: _trunk_far(r, 0.3)),
    ("off_board", lambda r: _off_board(r, _steps(C.off_board_s)),
     lambda r: _off_board(r, _steps(C.off_board_s) - 1)),
    ("angvel_spike", lambda r: _angvel(r, C.max_trunk_angvel + 0.5),
     lambda r: _angvel(r, 11.0)),                                   # a mounting hop
    ("accel_spike", lambda r: _accel(r, C.max_trunk_accel + 1.0),
     lambda r: _accel(r, 35.0)),                                    # a 0.5 m/s x 0.5 m/s kick
]


def _tripped(rec) -> set:
    alive = ev.alive_mask(rec["done"])
    return {c for c, v in cr.failures(rec, alive).items() if v[0]}


def test_ideal_episode_trips_nothing():
    initial, rec = _episode()
    assert _tripped(rec) == set()
    assert ev.summarize(initial, rec)["success_rate"] == 1.0


@pytest.mark.parametrize("name, trip, keep", CASES)
def test_criterion_trips_only_beyond_its_threshold(name, trip, keep):
    initial, rec = _episode()
    trip(rec)
    assert _tripped(rec) == {name}
    s = ev.summarize(initial, rec)
    group = "detachment" if name in cr.DETACHMENT else "abrupt_motion"
    assert s["success_rate"] == 0.0
    assert {c for c, n in s["failed_conditions"].items() if n} == {group}
    assert {c for c, n in {**s["detachment_causes"], **s["abrupt_causes"]}.items() if n} == {name}
    initial, rec = _episode()
    keep(rec)
    assert _tripped(rec) == set()
    assert ev.summarize(initial, rec)["success_rate"] == 1.0


def test_steps_after_the_end_do_not_count():
    """The records after a fall hold the next episode's reset pose: ignored."""
    initial, rec = _episode()
    rec["done"][0, 400] = 1.0
    rec["deck_quat"][0, 401:] = _quat(roll=1.5)
    rec["wheel_contact"][0, 401:] = 0.0
    rec["base_angvel"][0, 400] = [30.0, 0.0, 0.0]                   # the done step itself
    assert _tripped(rec) == set()


def test_longest_run_and_holds():
    mask = np.array([[1, 1, 0, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0, 0]], bool)
    np.testing.assert_array_equal(cr.longest_run(mask), [3, 0])
    assert cr.longer_than(0.5, 0.02) == 26 and cr.longer_than(0.1, 0.05) == 3


def test_criteria_config_is_checked():
    with pytest.raises(ConfigError, match="max_trunk_angvel"):
        cr.Criteria(max_trunk_angvel=0.0)
    with pytest.raises(ConfigError, match="min_wheels_down"):
        cr.Criteria(min_wheels_down=5)


def test_criteria_stats_report(capsys):
    """criteria_stats splits rides from falls; bad input is one line."""
    from dhal_jax.experiments import criteria_stats as cs
    initial, ride = _episode()
    _, fall = _episode()
    fall["done"][0, 300] = 1.0                                        # fails at 6 s
    fall["wheel_contact"][0, 280:300] = 0.0                           # its last 0.4 s: no wheel down
    fall["base_angvel"][0, 100] = [0.0, 12.0, 0.0]                    # before its last 0.5 s
    rec = {k: np.concatenate([ride[k], fall[k]]) for k in ride}
    out = cs.scenario_stats({"base_pos": np.zeros((2, 3))}, rec)
    assert out["episodes"] == 2 and out["falls"] == 1
    angvel = out["signals"]["trunk_angvel"]
    assert angvel["rides"]["max"] == 0.0 and angvel["falls_before_window"]["max"] == 12.0
    assert angvel["rides_episode_max"] == [0.0]
    runs = out["longest_runs_s"]["no_wheel"]
    assert runs == {"rides": 0.0, "falls_before_window": 0.0, "fall_window": 0.4}
    assert out["criteria_failures"] == {**dict.fromkeys(cr.CRITERIA, 0), "board_lifted": 1}
    assert cs.main(["--scenario", "moon"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown scenario 'moon'") and err.count("\n") == 1
