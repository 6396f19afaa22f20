"""The free feet's ground contacts in C MuJoCo episodes: how fast the FR, RR and RL feet land,
how deep they sink and how often a contact's normal tilts onto a side face (more than 45
degrees from vertical; docs/results.md, the height-field gap between MJX and C MuJoCo).

    python -m dhal_jax.experiments.foot_contacts [--checkpoint RUN] [--scenario uneven]
        [--episodes 10] [--seed 0] [--seconds S] [env.KEY=VALUE ...]

The episodes are ``dhal_jax.sim2sim``'s (the same seeds give the same episodes); each
scenario's JSON is its sim2sim summary plus ``feet``: ``touchdowns`` (a free foot's first
ground contact after none), ``touchdown_speed`` (its downward speed then, m/s: p50, p95,
max), ``deepest`` (each episode's deepest foot-ground penetration, m: mean, max),
``contacts`` (foot-ground contacts over all physics steps) and ``side_normal_share`` (the
share of them whose normal is tilted more than 45 degrees). Bad input prints one
``error: ...`` line and exits with status 2.
"""

import sys

import mujoco
import numpy as np

from dhal_jax.cli import DEFAULT_COMMAND
from dhal_jax.envs import robot
from dhal_jax.eval import parser, run_cli
from dhal_jax.runtime import configure_process
from dhal_jax.sim2sim import evaluate_c

#: Normals tilted further than this from vertical count as side faces.
SIDE_TILT_DEG = 45.0


class FootProbe:
    """``on_substep`` hook of ``sim2sim.CWorld``: the free feet's ground contacts, per episode
    (``end_episode`` after each)."""

    def __init__(self):
        self.feet = None
        self.speeds, self.deepest, self.contacts, self.side = [], [], 0, 0
        self._deepest, self._down = 0.0, set()

    def _setup(self, m):
        geom = mujoco.mjtObj.mjOBJ_GEOM
        self.feet = {mujoco.mj_name2id(m, geom, f"{leg}_foot") for leg in robot.FREE_FEET}
        self.ground = m.geom_bodyid == 0

    def __call__(self, m, d):
        if self.feet is None:
            self._setup(m)
        down, cos_side = set(), np.cos(np.radians(SIDE_TILT_DEG))
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 in self.feet and self.ground[c.geom2]:
                foot, up = c.geom1, -c.frame[2]          # the normal points from geom1 to geom2
            elif c.geom2 in self.feet and self.ground[c.geom1]:
                foot, up = c.geom2, c.frame[2]
            else:
                continue
            if c.dist >= 0:
                continue
            down.add(foot)
            self.contacts += 1
            self.side += up < cos_side
            self._deepest = max(self._deepest, -c.dist)
        vel = np.zeros(6)
        for foot in down - self._down:                   # touchdowns: the speed at first contact
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, foot, vel, 0)
            self.speeds.append(max(0.0, -vel[5]))
        self._down = down

    def end_episode(self):
        self.deepest.append(self._deepest)
        self._deepest, self._down = 0.0, set()

    def report(self) -> dict:
        speeds, deepest = np.asarray(self.speeds), np.asarray(self.deepest)
        p50, p95 = np.percentile(speeds, [50, 95]) if speeds.size else (0.0, 0.0)
        return {"touchdowns": int(speeds.size),
                "touchdown_speed": {"p50": round(float(p50), 3), "p95": round(float(p95), 3),
                                    "max": round(float(speeds.max(initial=0.0)), 3)},
                "deepest": {"mean": round(float(deepest.mean()) if deepest.size else 0.0, 4),
                            "max": round(float(deepest.max(initial=0.0)), 4)},
                "contacts": int(self.contacts),
                "side_normal_share": round(self.side / max(self.contacts, 1), 4)}


def evaluate_feet(params, learner_config, env_config, scenario, episodes=5, seed=0, seconds=None,
                  cycle_period=None, command=DEFAULT_COMMAND, progress=None) -> dict:
    """``sim2sim.evaluate_c`` of the scenario with the ``FootProbe`` report as ``feet``."""
    probe = FootProbe()

    def each(done, total):
        probe.end_episode()
        if progress is not None:
            progress(done, total)

    summary = evaluate_c(params, learner_config, env_config, scenario, episodes, seed, seconds,
                         cycle_period, command, on_substep=probe, progress=each)
    return {**summary, "feet": probe.report()}


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    p = parser("python -m dhal_jax.experiments.foot_contacts")
    p.description = __doc__.split("\n")[0]
    p.set_defaults(scenario="uneven")
    return run_cli(argv, p, evaluate_feet)


if __name__ == "__main__":
    sys.exit(main())
