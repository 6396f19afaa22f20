"""``EnvConfig.max_contacts``: MJX keeps the K most penetrating contact slots.

A slot that does not touch builds a zero constraint row, so while at most K slots touch the
limited world steps as the full one (to float rounding); the env reports how many touched
(``touching_contacts``) and where the limit was reached (``contacts_at_limit``).
"""

import jax
import mujoco
import numpy as np
import pytest

from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.mjx_quiet import mjx
from dhal_jax.envs.sim import at_contact_limit, load_scene, touching_contacts
from dhal_jax.envs.terrain import spawn_pads

STEPS = 40


def slots(model) -> int:
    return mjx.make_data(model)._impl.contact.dist.shape[0]


def held_keyframe(cfg, steps=STEPS):
    """MJX state after ``steps`` physics steps from the glide keyframe, holding its pose."""
    model = load_scene(cfg)
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mx, dx = mjx.put_model(model), mjx.put_data(model, d)
    step = jax.jit(lambda d: mjx.step(mx, d))
    touching = []
    for _ in range(steps):
        dx = step(dx)
        touching.append(int(touching_contacts(dx)))
    return dx, touching


def test_the_limit_sets_mjx_contact_slots_and_keeps_the_scene_numerics():
    full = load_scene(EnvConfig(scene="rough", contact_pairs_off=("trunk-floor",)))
    lean = load_scene(EnvConfig(scene="rough", contact_pairs_off=("trunk-floor",), max_contacts=20))
    assert (slots(full), slots(lean)) == (34, 20)
    assert mjx.make_data(full)._impl.efc_type.shape[0] - mjx.make_data(lean)._impl.efc_type.shape[0] == 14 * 4
    np.testing.assert_array_equal(spawn_pads(lean), spawn_pads(full))
    assert slots(load_scene(EnvConfig(max_contacts=8))) == 8


def test_below_the_limit_the_world_steps_as_with_every_slot():
    (full, touched), (lean, touched_lean) = held_keyframe(EnvConfig()), held_keyframe(EnvConfig(max_contacts=10))
    assert 4 <= max(touched) <= 10 and touched == touched_lean
    np.testing.assert_allclose(np.asarray(lean.qpos), np.asarray(full.qpos), atol=1e-5)
    np.testing.assert_allclose(np.asarray(lean.qvel), np.asarray(full.qvel), atol=1e-3)


def test_at_the_limit_it_is_reported():
    _, touched = held_keyframe(EnvConfig(max_contacts=2), steps=3)
    assert touched[-1] == 2
    assert bool(at_contact_limit(2, 2)) and not bool(at_contact_limit(1, 2))
    assert not bool(at_contact_limit(15, 0))


@pytest.mark.parametrize("value, message", [(-1, "integer >= 0"), (2.5, "integer >= 0")])
def test_bad_limits_fail_with_one_line(value, message):
    with pytest.raises(ConfigError, match=message):
        EnvConfig(max_contacts=value)


def test_a_limit_at_or_above_the_slots_keeps_them_all():
    assert slots(load_scene(EnvConfig(max_contacts=15))) == slots(load_scene(EnvConfig(max_contacts=40))) == 15


def test_contact_slots_reports_the_touching_slots_of_a_ride(capsys):
    """The shipped policy on flat ground (a tiny ride): every live step counted (the eval's:
    before the 5th, the timeout), the wheels touching, each limit's share and its smaller solver."""
    import json

    from dhal_jax.experiments import contact_slots

    assert contact_slots.main(["--episodes", "2", "--seconds", "0.1", "--limits", "4,12", "env.scene=flat"]) == 0
    out = json.loads(capsys.readouterr().out)
    touching = out["touching"]
    assert touching["steps"] == 2 * 4 and sum(touching["histogram"].values()) == touching["steps"]
    assert 4 <= touching["max"] <= 12 and touching["share_at_limit"]["4"] == 1.0
    # the shipped policy trained without the trunk-floor pair: 13 slots on flat ground
    assert out["cost"]["all"]["contacts"] == 13 and out["cost"]["12"]["contacts"] == 12
    assert out["cost"]["12"]["constraint_rows"] == out["cost"]["all"]["constraint_rows"] - 4
