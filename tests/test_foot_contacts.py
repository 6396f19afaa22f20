"""The free feet's ground contacts (``EnvConfig.foot_ground_timeconst``; docs/results.md, the
height-field gap between MJX and C MuJoCo).

The field sets the FR, RR, RL feet's pairs with every ground geom and nothing else; a foot
stamped down at the policy's 4.5 m/s sinks 2-5 cm into the plane at MuJoCo's default 0.02 s
and two thirds as deep at 0.01 s; sunk that deep into a height field, C MuJoCo's collider
returns side-face contacts with no upward normal, where MJX's returns the surface normal;
``dhal_jax.experiments.foot_contacts`` measures landings and sinking in C MuJoCo episodes.
"""

import json

import jax
import mujoco
import numpy as np
import pytest

from dhal_jax.config_utils import ConfigError
from dhal_jax.envs import robot
from dhal_jax.envs.config import EnvConfig
from dhal_jax.envs.mjx_quiet import mjx
from dhal_jax.envs.sim import foot_ground_pairs, load_scene
from dhal_jax.experiments import foot_contacts

STAMP_SPEED = 4.5          # m/s, the shipped policy's fastest push-foot touchdowns (C MuJoCo)
FOOT_RADIUS = 0.02

HFIELD_SPHERE = """
<mujoco>
  <option timestep="0.005"/>
  <asset><hfield name="h" nrow="5" ncol="5" size="0.2 0.2 0.05 0.05"/></asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="h"/>
    <body name="foot" pos="0 0 0.1"><freejoint/><geom name="foot" type="sphere" size="0.02" mass="0.5"/></body>
  </worldbody>
  <contact><pair geom1="foot" geom2="floor" condim="3"/></contact>
</mujoco>"""

PLANE_SPHERE = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="foot" pos="0 0 0.1"><freejoint/><geom name="foot" type="sphere" size="0.02" mass="0.5"/></body>
  </worldbody>
  <contact><pair geom1="foot" geom2="floor" condim="3" solref="{tc} 1"/></contact>
</mujoco>"""


def test_the_time_constant_applies_to_the_free_feet_on_the_ground_only():
    for scene in ("flat", "step", "course"):
        base, stiff = load_scene(EnvConfig(scene=scene)), load_scene(EnvConfig(scene=scene, foot_ground_timeconst=0.01))
        feet = foot_ground_pairs(stiff)
        names = [stiff.pair(i).name for i in feet]
        assert all(n.split("_foot-")[0] in robot.FREE_FEET for n in names) and len(names) >= 3, names
        np.testing.assert_allclose(stiff.pair_solref[feet, 0], 0.01)
        others = np.setdiff1d(np.arange(stiff.npair), feet)
        np.testing.assert_array_equal(stiff.pair_solref[others], base.pair_solref[others])
        np.testing.assert_allclose(base.pair_solref[:, 0], 0.02)           # the default: MuJoCo's
    with pytest.raises(ConfigError, match="foot_ground_timeconst must be >= 2 sim_dt"):
        EnvConfig(foot_ground_timeconst=0.005)


def _deepest_sinking(tc: float) -> float:
    m = mujoco.MjModel.from_xml_string(PLANE_SPHERE.format(tc=tc))
    d = mujoco.MjData(m)
    d.qpos[2] = FOOT_RADIUS
    d.qvel[2] = -STAMP_SPEED
    deepest = 0.0
    for _ in range(60):
        mujoco.mj_step(m, d)
        deepest = max(deepest, FOOT_RADIUS - d.qpos[2])
    return deepest


def test_a_stamping_foot_sinks_less_with_the_stiffer_contact():
    soft, stiff = _deepest_sinking(0.02), _deepest_sinking(0.01)
    assert 0.02 < soft < 0.05 and stiff < 0.7 * soft          # 36 mm against 23 mm


def test_a_sunk_foot_gets_no_upward_contact_in_c_but_does_in_mjx():
    m = mujoco.MjModel.from_xml_string(HFIELD_SPHERE)
    m.hfield_data[:] = 1.0                                   # level, 5 cm above the prisms' base
    d = mujoco.MjData(m)
    surface = m.hfield_size[0, 2]
    d.qpos[:3] = [0.05, 0.05, surface + FOOT_RADIUS - 0.025]   # 25 mm deep, on a cell's diagonal
    mujoco.mj_forward(m, d)
    c_up = [d.contact.frame[i, 2] for i in range(d.ncon)]
    assert d.ncon >= 1 and max(c_up) < 0.5                   # only side faces: no upward push
    out = jax.jit(mjx.forward)(mjx.put_model(m), mjx.put_data(m, d))
    active = np.asarray(out._impl.contact.dist) < 0
    normals = np.asarray(out._impl.contact.frame)[active, 0, :]
    assert active.any() and normals[:, 2].min() > 0.99       # MJX: the surface's normal


def test_the_foot_contact_probe_reports_landings_and_sinking(capsys):
    """On the plane (ceramic) the probe sees the push feet land and sink, and no contact normal
    off the vertical: the normal's sign convention (geom1 to geom2) is read right."""
    assert foot_contacts.main(["--scenario", "ceramic", "--episodes", "2", "--seconds", "3"]) == 0
    feet = json.loads(capsys.readouterr().out)["ceramic"]["feet"]
    assert feet["touchdowns"] > 10 and feet["contacts"] > feet["touchdowns"]
    assert 0.5 < feet["touchdown_speed"]["p95"] <= feet["touchdown_speed"]["max"] < 10.0
    assert 0.005 < feet["deepest"]["mean"] <= feet["deepest"]["max"] < 0.06
    assert feet["side_normal_share"] == 0.0
