"""The MJX scene: loading ``mjcf/scene_<scene>.xml`` and reading a ``SimFrame`` off ``mjx.Data``.

Contact forces are decoded from the solver's constraint forces (``d._impl.efc_force``): with
a pyramidal cone and condim 3, a contact's normal force is the sum of its 4 pyramid-edge
forces. Each SimFrame force entry sums the contacts between its geom and a set of geoms
(``SceneIndex.force_geom`` / ``force_other``, looked up by name); in MJX the contact list's
geoms are constants of the model, so the mapping folds away under jit. Ground = every geom
of the world body. The FL foot rides the deck on its ball joint and has no foot-deck contact:
its ``foot_board_force`` is always 0 (contacts.py counts it on board by position).
``collision_force`` holds the trunk's and the FR, RR, RL shins' contact forces (COLLISION_GEOMS).
"""

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
from dhal_jax.envs.mjx_quiet import mjx

from dhal_jax.config_utils import check
from dhal_jax.envs import robot
from dhal_jax.envs.terrain import step_plate
from dhal_jax.envs.types import SimFrame
from dhal_jax.resources import mjcf_path

#: Geoms whose contacts are undesired collisions (SimFrame.collision_force order).
COLLISION_GEOMS = ("trunk", "FR_calf", "RR_calf", "RL_calf")
#: Pyramid edges per contact (condim 3).
PYRAMID_EDGES = 4


def scene_path(scene: str):
    return mjcf_path(f"scene_{scene}.xml")


def load_scene(cfg) -> mujoco.MjModel:
    """MjModel of ``cfg.scene`` with the EnvConfig's timestep, solver and its iterations and
    the free feet's ground-contact time constant, less the contact pairs
    ``cfg.contact_pairs_off`` (ConfigError naming any the scene lacks), keeping at most
    ``cfg.max_contacts`` contact slots in MJX (all of a scene that has no more)."""
    path = str(scene_path(cfg.scene))
    if cfg.contact_pairs_off or cfg.max_contacts:
        spec = mujoco.MjSpec.from_file(path)
        _drop_pairs(spec, cfg)
        if cfg.max_contacts:
            _limit_contacts(spec, cfg.max_contacts)
        model = spec.compile()
    else:
        model = mujoco.MjModel.from_xml_path(path)
    model.opt.timestep = cfg.sim_dt
    model.opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[cfg.solver]
    model.opt.iterations = cfg.solver_iterations
    model.opt.ls_iterations = cfg.solver_ls_iterations
    model.pair_solref[foot_ground_pairs(model), 0] = cfg.foot_ground_timeconst
    return model


def _drop_pairs(spec: mujoco.MjSpec, cfg) -> None:
    pairs = {p.name: p for p in spec.pairs}
    unknown = [n for n in cfg.contact_pairs_off if n not in pairs]
    check(not unknown, f"scene {cfg.scene!r} has no contact pair {', '.join(unknown)}; "
                       f"its pairs: {', '.join(pairs)}")
    for name in set(cfg.contact_pairs_off):
        spec.delete(pairs[name])


def _limit_contacts(spec: mujoco.MjSpec, limit: int) -> None:
    """MJX's numeric ``max_contact_points`` = ``limit`` (MJX keeps every slot of a scene that
    has no more), made the model's first numeric: MJX reads it from ``numeric_data`` at the
    numeric's id, which is its address only then."""
    numerics = [(n.name, list(n.data)) for n in spec.numerics]
    for n in list(spec.numerics):
        spec.delete(n)
    for name, data in [("max_contact_points", [limit]), *numerics]:
        numeric = spec.add_numeric()
        numeric.name, numeric.data = name, data


def foot_ground_pairs(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the contact pairs of a free foot (FR, RR, RL) with a world geom."""
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in robot.FREE_FEET}
    ground = model.geom_bodyid == 0
    return np.array([i for i in range(model.npair)
                     if (model.pair_geom1[i] in feet and ground[model.pair_geom2[i]])
                     or (model.pair_geom2[i] in feet and ground[model.pair_geom1[i]])], np.int32)


def _ids(model, kind, names):
    """Ids of ``names`` (objects of ``kind``); ValueError naming any the model lacks."""
    ids = np.array([mujoco.mj_name2id(model, kind, n) for n in names], np.int32)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise ValueError(f"scene model lacks {', '.join(missing)}")
    return ids


@dataclasses.dataclass(frozen=True, eq=False)
class SceneIndex:
    """Static ids and addresses of the scene (numpy), looked up by name."""

    trunk: int
    deck: int
    root_qpos: int
    root_dof: int
    joint_qpos: np.ndarray     # (12,) robot.JOINT_NAMES
    joint_dof: np.ndarray      # (12,)
    feet: np.ndarray           # (4,) foot geoms, robot.LEGS order
    targets: np.ndarray        # (4,) deck marker sites
    force_geom: np.ndarray     # (16,) geom of each SimFrame force entry:
                               # foot_board 4 | foot_ground 4 | wheel_ground 4 | collision 4
    force_other: np.ndarray    # (16, ngeom) bool: contacts of force_geom with these geoms count
    plate: object = None       # (geom id, half height) of the course scene's step plate, or None

    @staticmethod
    def build(model: mujoco.MjModel) -> "SceneIndex":
        body, geom, site, joint = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM,
                                   mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_JOINT)
        jids = _ids(model, joint, robot.JOINT_NAMES)
        (root,) = _ids(model, joint, ("root",))
        feet = _ids(model, geom, robot.FOOT_GEOMS)
        wheels = _ids(model, geom, robot.WHEEL_GEOMS)
        (deck_geom,) = _ids(model, geom, ("deck",))
        collision = _ids(model, geom, COLLISION_GEOMS)
        trunk, deck_body = _ids(model, body, ("trunk", "deck"))
        if model.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL or np.any(model.pair_dim != 3):
            raise ValueError("contact decoding needs a pyramidal cone and condim 3 on every pair")
        ground = model.geom_bodyid == 0
        deck = np.arange(model.ngeom) == deck_geom
        every = np.ones(model.ngeom, bool)
        other = [deck] * 4 + [ground] * 8 + [every] * 4
        return SceneIndex(
            trunk=int(trunk),
            deck=int(deck_body),
            root_qpos=int(model.jnt_qposadr[root]),
            root_dof=int(model.jnt_dofadr[root]),
            joint_qpos=model.jnt_qposadr[jids].astype(np.int32),
            joint_dof=model.jnt_dofadr[jids].astype(np.int32),
            feet=feet,
            targets=_ids(model, site, robot.TARGET_SITES),
            force_geom=np.concatenate([feet, feet, wheels, collision]),
            force_other=np.stack(other),
            plate=step_plate(model),
        )


def contact_normal_forces(d: mjx.Data) -> jnp.ndarray:
    """Normal force (ncon,) of every contact of the MJX contact list (0 where inactive)."""
    contact = d._impl.contact
    addr = contact.efc_address
    edges = d._impl.efc_force[jnp.maximum(addr, 0)[:, None] + jnp.arange(PYRAMID_EDGES)[None]]
    return jnp.where(addr >= 0, edges.sum(-1), 0.0)


def touching_contacts(d: mjx.Data) -> jnp.ndarray:
    """Contact slots of the MJX contact list that touch (penetrate beyond their margin)."""
    contact = d._impl.contact
    return jnp.sum(contact.dist - contact.includemargin < 0).astype(jnp.int32)


def at_contact_limit(touching, limit: int):
    """1 where ``touching`` slots reached ``limit`` (``EnvConfig.max_contacts``; 0: no limit)."""
    return jnp.asarray(limit > 0) & (jnp.asarray(touching) >= limit)


def body_linvel(d: mjx.Data, body: int, root: int) -> jnp.ndarray:
    """World-frame linear velocity of ``body``'s frame origin (cvel is about the subtree com)."""
    cvel = d.cvel[body]
    return cvel[3:] + jnp.cross(cvel[:3], d.xpos[body] - d.subtree_com[root])


def contact_map(d: mjx.Data, idx: SceneIndex) -> jnp.ndarray:
    """(16, ncon) 0/1: which contacts of the list add to each SimFrame force entry."""
    g1, g2 = d._impl.contact.geom[:, 0], d._impl.contact.geom[:, 1]
    geom = jnp.asarray(idx.force_geom)[:, None]
    other = jnp.asarray(idx.force_other)
    hit = ((g1[None] == geom) & other[:, g2]) | ((g2[None] == geom) & other[:, g1])
    return hit.astype(jnp.float32)


def read_frame(d: mjx.Data, idx: SceneIndex) -> SimFrame:
    """The SimFrame of one env's ``mjx.Data`` (see ``envs/types.py``)."""
    forces = contact_map(d, idx) @ contact_normal_forces(d)
    v = idx.root_dof
    return SimFrame(
        base_pos=d.xpos[idx.trunk],
        base_quat=d.xquat[idx.trunk],
        base_linvel=d.qvel[v:v + 3],
        base_angvel=d.qvel[v + 3:v + 6],
        q=d.qpos[idx.joint_qpos],
        qd=d.qvel[idx.joint_dof],
        tau=d.actuator_force,
        deck_pos=d.xpos[idx.deck],
        deck_quat=d.xquat[idx.deck],
        deck_linvel=body_linvel(d, idx.deck, idx.trunk),
        feet_pos=d.geom_xpos[idx.feet],
        targets_pos=d.site_xpos[idx.targets],
        foot_board_force=forces[0:4],
        foot_ground_force=forces[4:8],
        wheel_ground_force=forces[8:12],
        collision_force=forces[12:16],
    )
