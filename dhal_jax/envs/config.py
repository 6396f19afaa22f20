"""Configuration of the skateboard world (paper Sec. III-C, Table II, appendix tables).

Defaults follow the authors' released implementation where the paper is silent; where the
two disagree, the choice is a field here (its comment names both values).
"""

import dataclasses
import math

from dhal_jax.config_utils import check

#: mjcf/scene_<name>.xml: flat (training), the test scenes slope, step, uneven (dhal_jax.eval),
#: rough (training on patches of bumps, ramps and steps, mjcf/make_rough.py), course (rough
#: plus 6 m ramps and a box step, mjcf/make_course.py)
SCENES = ("flat", "slope", "step", "uneven", "rough", "course")
SOLVERS = ("newton", "cg")


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Reward weights (appendix table "Reward weights", multi-critic column)."""

    # glide critic
    feet_on_board: float = 0.3
    contact_num: float = 0.3
    feet_distance: float = 1.8
    joint_pos: float = 1.2
    glide_hip_pos: float = 1.2
    # push critic
    lin_vel: float = 1.6
    ang_vel: float = 0.8
    push_hip_pos: float = 0.6
    orientation: float = -2.0
    push_feet_ground: float = 0.0   # not in the paper's table (module docstring)
    push_stance: float = 0.0        # not in the paper's table: both FR and RR on the ground
    push_feet_distance: float = 0.0  # not in the paper's table: FR, RR towards the ground beside the deck
    push_joint_pos: float = 0.0     # not in the paper's table: all joints towards the push (default) pose
    # sim2real critic
    wheel_contact: float = 0.8
    board_height: float = 1.0
    joint_acc: float = -2.5e-7
    collisions: float = -1.0
    action_rate: float = -0.22
    delta_torques: float = -1.0e-7
    torques: float = -1.0e-5
    lin_vel_z: float = -0.1
    ang_vel_xy: float = -0.01
    base_orientation: float = -25.0


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    # --- scene and timing ---
    scene: str = "flat"                 # mjcf/scene_<scene>.xml
    sim_dt: float = 0.005               # physics step (reference 0.005 s)
    decimation: int = 4                 # physics steps per control step (50 Hz policy)
    episode_length_s: float = 20.0
    solver_iterations: int = 4          # MJX solver; 2 lets the robot sink through the deck
    solver_ls_iterations: int = 8
    solver: str = "newton"              # MJX constraint solver: "newton" (reference-like) or "cg"
    # Contact pairs (their MJCF <pair> names) left out of the scene: a coarser world that
    # MJX's fixed-size solver steps faster (every pair costs constraint rows, touching or not)
    contact_pairs_off: tuple = ()
    # Time constant (solref[0], s) of the free feet's (FR, RR, RL) contacts with the ground.
    # MuJoCo's default 0.02 lets a stamping foot sink 3-5 cm; on a height field C MuJoCo then
    # holds it by the cells' side faces where MJX pushes it up (docs/results.md). 0.01 = 2 sim_dt
    # is the stiffest MuJoCo advises.
    foot_ground_timeconst: float = 0.02
    # Contact slots MJX keeps per step (its ``max_contact_points``): the K most penetrating of
    # the scene's slots (rough: 34, course: 41), so the solver builds fewer constraint rows. A
    # slot that does not touch adds a zero row, so the world is unchanged (to float rounding)
    # while at most K slots touch; metric ``touching_contacts`` shows how many do. 0, or K at
    # or above the scene's slots (flat: 13 without trunk-floor): all slots.
    max_contacts: int = 0
    # --- commands ---
    cmd_vx_range: tuple = (-1.6, 1.6)
    cmd_yaw_range: tuple = (-0.8, 0.8)
    cmd_deadband: float = 0.2           # |vx|, |yaw| <= deadband -> 0
    cmd_resample_s: float = 10.0
    # --- phase (Table II) ---
    cycle_period_s: float = 4.0         # T; deployment used 2.5 s
    still_threshold: float = 0.15       # ||cmd|| below -> still
    phase_lpf_alpha: float = 0.35       # c <- alpha * new + (1 - alpha) * old (settles at 1)
    phase_lpf_reference_bug: bool = False  # reference's 0.35 new + 0.75 old (settles at 1.4)
    # --- observations ---
    history_len: int = 20
    obs_noise: bool = True
    noise_euler: float = 0.08
    noise_angvel: float = 0.4
    noise_gravity: float = 0.05
    noise_q: float = 0.05
    noise_qd: float = 0.1
    # --- rewards ---
    rewards: RewardWeights = RewardWeights()   # weights of every term (env.rewards.NAME=...)
    clip_group_rewards: bool = True     # reference clips each group's total at >= 0
    contact_force_threshold: float = 2.0   # N, a foot/wheel is in contact above this
    on_board_distance: float = 0.06     # m, foot within this of its deck marker
    on_board_height: float = 0.05       # m, |foot z - marker z| below this
    on_board_force_distance: float = 0.12  # m, a pressed foot (board force) within this counts
    collision_force_threshold: float = 0.1
    board_body_height: float = 0.15     # target z_body - z_deck
    # --- domain randomisation (appendix table) ---
    randomize: bool = True              # master switch; the randomize_* fields switch pieces
    randomize_friction: bool = True
    randomize_mass: bool = True
    randomize_com: bool = True
    randomize_motor_strength: bool = True
    randomize_delay: bool = True
    randomize_rolling_force: bool = True  # off: the midpoint of rolling_force_range
    friction_range: tuple = (0.6, 2.0)
    added_mass_range: tuple = (0.0, 3.0)
    com_offset_range: tuple = (-0.2, 0.2)   # paper "Added COM" [-0.2, 0.2]; metres? see docs
    com_offset_scale: float = 0.05          # metres per unit of com_offset_range (reference uses cm-scale shifts)
    motor_strength_range: tuple = (0.8, 1.2)
    push_robots: bool = True
    push_interval_s: float = 8.0
    push_max_vel: float = 0.5
    action_delay_range_s: tuple = (0.0, 0.02)
    # The paper's rolling-friction compensation (appendix) pushes the deck *along* its velocity,
    # making up for Isaac Gym's poorly rolling wheels. MuJoCo's wheels roll almost freely: with
    # the paper's 17.5 N a gliding board goes from 1 m/s to 3.8 m/s in 3 s (0.8 m/s without),
    # so it is off by default here. rolling_sign -1 turns the same force into a resistance
    # (the "carpet" evaluation scenario).
    rolling_friction: bool = False
    rolling_sign: float = 1.0           # +1: paper's formula (along velocity), -1: resistance
    rolling_force_range: tuple = (10.0, 25.0)
    rolling_speed_threshold: float = 0.3
    # Height of the course scene's box step ("step_plate") per episode, U(step_height_range) m
    # (off: the midpoint); it brackets the single-step test's 1.5 cm. Other scenes have no plate.
    randomize_step_height: bool = True
    step_height_range: tuple = (0.01, 0.02)
    # --- termination ---
    max_trunk_tilt: float = 1.3
    max_board_tilt: float = 1.2
    max_yaw_diff: float = 0.8
    # --- physics faults (that env alone is reset, metric physics_fault, its step weighs 0) ---
    fault_max_qvel: float = 1000.0      # rad/s or m/s, any dof: wheels spin ~150 rad/s at 5 m/s
    fault_max_position: float = 1000.0  # m, any body coordinate: a 20 s episode covers ~100 m at 5 m/s
    # --- reset ---
    glide_reset_fraction: float = 0.5
    # Start each episode on a random one of the scene's start pads (its custom numeric
    # "spawn_pads", x y z per pad: the rough scene), the keyframe shifted by the pad's x, y, z;
    # a scene without pads, or False: at the origin (envs/terrain.py)
    spawn_pads: bool = True

    def __post_init__(self):
        check(self.scene in SCENES, f"unknown scene {self.scene!r}; choose one of {', '.join(SCENES)}")
        check(self.sim_dt > 0, f"sim_dt must be > 0, got {self.sim_dt}")
        check(self.decimation >= 1, f"decimation must be >= 1, got {self.decimation}")
        check(self.episode_length_s > 0, f"episode_length_s must be > 0, got {self.episode_length_s}")
        check(self.cycle_period_s > 0, f"cycle_period_s must be > 0, got {self.cycle_period_s}")
        check(0 < self.phase_lpf_alpha <= 1, f"phase_lpf_alpha must be in (0, 1], got {self.phase_lpf_alpha}")
        check(self.history_len >= 1, f"history_len must be >= 1, got {self.history_len}")
        check(self.solver_iterations >= 1, f"solver_iterations must be >= 1, got {self.solver_iterations}")
        check(self.solver_ls_iterations >= 1, f"solver_ls_iterations must be >= 1, got {self.solver_ls_iterations}")
        check(self.solver in SOLVERS, f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}")
        check(isinstance(self.contact_pairs_off, tuple)
              and all(isinstance(n, str) for n in self.contact_pairs_off),
              f"contact_pairs_off must be contact pair names, got {self.contact_pairs_off!r}")
        check(self.foot_ground_timeconst >= 2 * self.sim_dt,
              f"foot_ground_timeconst must be >= 2 sim_dt ({2 * self.sim_dt:g} s), got {self.foot_ground_timeconst}")
        check(isinstance(self.max_contacts, int) and self.max_contacts >= 0,
              f"max_contacts must be an integer >= 0 (0: every contact slot), got {self.max_contacts!r}")
        check(self.fault_max_qvel > 0, f"fault_max_qvel must be > 0, got {self.fault_max_qvel}")
        check(self.fault_max_position > 0, f"fault_max_position must be > 0, got {self.fault_max_position}")
        check(0.0 <= self.glide_reset_fraction <= 1.0,
              f"glide_reset_fraction must be in [0, 1], got {self.glide_reset_fraction}")
        for name in ("cmd_vx_range", "cmd_yaw_range", "friction_range", "added_mass_range",
                     "com_offset_range", "motor_strength_range", "action_delay_range_s",
                     "rolling_force_range", "step_height_range"):
            lo, hi = getattr(self, name)
            check(lo <= hi, f"{name} must be (low, high) with low <= high, got {(lo, hi)}")
        check(self.rolling_sign in (1.0, -1.0), f"rolling_sign must be 1 or -1, got {self.rolling_sign}")
        check(self.friction_range[0] > 0, f"friction_range must be positive, got {self.friction_range}")
        check(self.action_delay_range_s[0] >= 0, "action_delay_range_s must be >= 0")
        check(0 < self.step_height_range[0] and self.step_height_range[1] <= 0.1,
              f"step_height_range must lie in (0, 0.1] m, got {self.step_height_range}")
        lo, hi = self.delay_substeps_range
        check(lo <= hi, f"action_delay_range_s {self.action_delay_range_s} holds no whole multiple of sim_dt")
        check(self.on_board_force_distance >= self.on_board_distance,
              "on_board_force_distance must be >= on_board_distance")
        check(self.on_board_distance > 0 and self.on_board_height > 0,
              "on_board_distance and on_board_height must be > 0")

    @property
    def control_dt(self) -> float:
        return self.sim_dt * self.decimation

    @property
    def delay_substeps_range(self) -> tuple:
        """(low, high) inclusive action delay in whole physics substeps of sim_dt."""
        lo_s, hi_s = self.action_delay_range_s
        return math.ceil(lo_s / self.sim_dt - 1e-9), math.floor(hi_s / self.sim_dt + 1e-9)

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.control_dt))
