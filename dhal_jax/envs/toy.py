"""Small pure-JAX environments with the skateboard env's interface, for fast trainer tests.

``toy_hybrid`` is a point mass on a line with two contact modes, a hybrid system in the
paper's sense (Sec. III-A): with the "foot" on the ground (contact 1, push mode) the action
accelerates the mass against ground drag; with the foot on the "board" (contact 0, glide
mode) the mass coasts with little drag. ``action[1] > 0`` puts the foot down. A phase cycle
(period ``cycle_period_s``, first half push, second half glide, as the paper's Table II
indicators; a random offset per episode) decides which reward group is active:

- glide (x glide indicator): ``on_board`` (foot up) and ``speed`` (keep the command speed);
- push (x push indicator): ``tracking`` (reach the command speed) and ``contact`` (foot down);
- sim2real (always): ``alive`` minus ``action_rate`` and ``action_mag`` penalties.

Each term is weighted and multiplied by ``dt``; group totals are clipped at >= 0 when
``clip_group_rewards`` (as the skateboard world). Episodes end on a timeout
(``episode_steps``, truncation) or when the speed exceeds ``max_speed`` (failure), and reset
automatically. Sizes (``ObsSpec``): actor frame = v, command, sin/cos phase, last action;
dynamics = clean v, sin/cos phase + the contact flag; critic = privileged state (the
clean v first).

``nan_reward_after_steps`` poisons the glide reward with NaN once an env has taken that many
steps in total (a test hook for the trainer's NaN stop; -1 disables it). A non-finite speed
is a physics fault, as in the skateboard world: the env is reset, ``metrics["physics_fault"]``
is 1 and the step earns nothing.

Usage: ``env = make_toy("toy_hybrid", history_len=20)``; ``env.reset(key)``, ``env.step(s, a)``.
"""

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from dhal_jax.config_utils import check, replace_checked
from dhal_jax.envs.rewards import GROUPS
from dhal_jax.envs.types import ObsSpec, State

#: Per-term weights of each reward group (the toy's analogue of the paper's Table II).
REWARD_WEIGHTS = {
    "glide": {"on_board": 1.0, "speed": 0.5},
    "push": {"tracking": 1.5, "contact": 0.5},
    "sim2real": {"alive": 0.2, "action_rate": -0.01, "action_mag": -0.002},
}


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    history_len: int = 20
    action_size: int = 2
    dt: float = 0.05
    episode_steps: int = 100
    cycle_period_s: float = 2.0
    cmd_range: tuple = (0.5, 1.5)
    push_gain: float = 3.0          # acceleration per unit action (action scaled to [-1, 1])
    push_drag: float = 1.0          # ground drag in push mode (1/s)
    glide_drag: float = 0.1         # rolling drag in glide mode (1/s)
    max_speed: float = 4.0          # |v| above -> failure
    obs_noise: float = 0.0          # std of the noise on the actor's velocity
    clip_group_rewards: bool = True
    nan_reward_after_steps: int = -1

    def __post_init__(self):
        check(self.history_len >= 1, f"history_len must be >= 1, got {self.history_len}")
        check(self.action_size >= 2, f"action_size must be >= 2, got {self.action_size}")
        check(self.dt > 0, f"dt must be > 0, got {self.dt}")
        check(self.episode_steps >= 1, f"episode_steps must be >= 1, got {self.episode_steps}")
        check(self.cycle_period_s > 0, f"cycle_period_s must be > 0, got {self.cycle_period_s}")
        check(self.cmd_range[0] <= self.cmd_range[1], f"cmd_range must be (low, high), got {self.cmd_range}")
        check(self.max_speed > 0, f"max_speed must be > 0, got {self.max_speed}")
        check(self.obs_noise >= 0, f"obs_noise must be >= 0, got {self.obs_noise}")


@struct.dataclass
class ToyPhys:
    """The toy's physical state (one env)."""

    v: jax.Array            # speed
    cmd: jax.Array          # commanded speed
    contact: jax.Array      # 1.0 foot on the ground (push mode), 0.0 on the board (glide mode)
    t: jax.Array            # int32 steps in this episode
    phase0: jax.Array       # phase offset of this episode (desynchronises the envs)
    steps_total: jax.Array  # int32 steps over all episodes (for the NaN test hook)
    last_action: jax.Array  # (action,)
    key: jax.Array


class ToyHybridEnv:
    """Point mass with a push and a glide contact mode (see module docstring)."""

    def __init__(self, config: ToyConfig = ToyConfig()):
        self.config = config
        self.obs_spec = ObsSpec(history=config.history_len, frame=4 + config.action_size,
                                critic=8, dynamics=3, contacts=1, action=config.action_size,
                                velocity_start=0, velocity_size=1)

    # --- pure helpers ---
    def _phase(self, p: ToyPhys):
        """Cycle fraction in [0, 1): first half push, second half glide."""
        c = self.config
        return jnp.mod(p.t * c.dt / c.cycle_period_s + p.phase0, 1.0).astype(jnp.float32)

    def _frame(self, p: ToyPhys, v_obs):
        phi = 2 * jnp.pi * self._phase(p)
        return jnp.concatenate([jnp.stack([v_obs, p.cmd, jnp.sin(phi), jnp.cos(phi)]), p.last_action])

    def _critic(self, p: ToyPhys):
        phi_frac = self._phase(p)
        phi = 2 * jnp.pi * phi_frac
        push = (phi_frac < 0.5).astype(jnp.float32)
        return jnp.stack([p.v, p.cmd, jnp.sin(phi), jnp.cos(phi), p.contact, 1.0 - push, push,
                          p.t / self.config.episode_steps])

    def _dynamics(self, p: ToyPhys):
        phi = 2 * jnp.pi * self._phase(p)
        return jnp.stack([p.v, jnp.sin(phi), jnp.cos(phi), p.contact])

    def _noisy_v(self, p: ToyPhys, key):
        return p.v + self.config.obs_noise * jax.random.normal(key)

    def _initial(self, key, steps_total):
        c = self.config
        k_cmd, k_v, k_c, k_phase, k_next = jax.random.split(key, 5)
        cmd = jax.random.uniform(k_cmd, minval=c.cmd_range[0], maxval=c.cmd_range[1])
        return ToyPhys(v=jax.random.uniform(k_v, maxval=cmd), cmd=cmd,
                       contact=jax.random.bernoulli(k_c).astype(jnp.float32),
                       t=jnp.int32(0), phase0=jax.random.uniform(k_phase), steps_total=steps_total,
                       last_action=jnp.zeros((c.action_size,), jnp.float32), key=k_next)

    def _rewards(self, p: ToyPhys, new: ToyPhys, action):
        c = self.config
        push_ind = (self._phase(p) < 0.5).astype(jnp.float32)
        glide_ind = 1.0 - push_ind
        err2 = jnp.square(new.v - new.cmd)
        raw = {
            "glide": {"on_board": 1.0 - new.contact, "speed": jnp.exp(-err2 / 0.5)},
            "push": {"tracking": jnp.exp(-err2 / 0.25), "contact": new.contact},
            "sim2real": {"alive": jnp.float32(1.0),
                         "action_rate": jnp.sum(jnp.square(action - p.last_action)),
                         "action_mag": jnp.sum(jnp.square(action))},
        }
        indicator = {"glide": glide_ind, "push": push_ind, "sim2real": jnp.float32(1.0)}
        metrics, reward = {}, {}
        for g in GROUPS:
            total = jnp.float32(0.0)
            for name, w in REWARD_WEIGHTS[g].items():
                term = w * c.dt * indicator[g] * raw[g][name]
                metrics[f"{g}/{name}"] = term
                total = total + term
            reward[g] = jnp.maximum(total, 0.0) if c.clip_group_rewards else total
        poisoned = (c.nan_reward_after_steps >= 0) & (new.steps_total >= c.nan_reward_after_steps)
        reward["glide"] = jnp.where(poisoned, jnp.nan, reward["glide"])
        metrics.update(phase=self._phase(p), glide_indicator=glide_ind, push_indicator=push_ind)
        return reward, metrics

    # --- interface ---
    def reset(self, key) -> State:
        return self._observe_reset(self._initial(key, jnp.int32(0)))

    def start(self, key) -> State:
        """A fresh episode entered at a random step (as ``SkateboardEnv.start``)."""
        k_reset, k_step = jax.random.split(key)
        t = jax.random.randint(k_step, (), 0, self.config.episode_steps)
        return self._observe_reset(self._initial(k_reset, jnp.int32(0)).replace(t=t))

    def _observe_reset(self, p: ToyPhys) -> State:
        key, k_noise = jax.random.split(p.key)
        p = p.replace(key=key)
        frame = self._frame(p, self._noisy_v(p, k_noise))
        critic = self._critic(p)
        obs = {"actor": jnp.tile(frame, (self.config.history_len, 1)), "critic": critic,
               "dynamics": self._dynamics(p)}
        zero = jnp.float32(0.0)
        reward = {g: zero for g in GROUPS}
        metrics = {f"{g}/{n}": zero for g in GROUPS for n in REWARD_WEIGHTS[g]}
        metrics.update(phase=self._phase(p), glide_indicator=zero, push_indicator=zero,
                       physics_fault=zero, episode_length=p.t.astype(jnp.float32))
        return State(pipeline_state=p, obs=obs, reward=reward, done=zero, metrics=metrics,
                     info={"truncation": zero, "terminal_critic": critic})

    def step(self, state: State, action) -> State:
        c = self.config
        p = state.pipeline_state
        action = jnp.clip(action, -3.0, 3.0)
        contact = (action[1] > 0).astype(jnp.float32)
        thrust = c.push_gain * action[0] / 3.0
        accel = jnp.where(contact > 0, thrust - c.push_drag * p.v, -c.glide_drag * p.v)
        key, k_reset, k_noise = jax.random.split(p.key, 3)
        new = p.replace(v=p.v + c.dt * accel, contact=contact, t=p.t + 1,
                        steps_total=p.steps_total + 1, last_action=action, key=key)
        bad = ~jnp.isfinite(new.v)
        new = new.replace(v=jnp.where(bad, 0.0, new.v))   # a fault's frame is of no real state
        reward, metrics = self._rewards(p, new, action)
        reward = {g: jnp.where(bad, 0.0, r) for g, r in reward.items()}
        failed = (jnp.abs(new.v) > c.max_speed) | bad
        timeout = new.t >= c.episode_steps
        done = (failed | timeout).astype(jnp.float32)
        truncation = (timeout & ~failed).astype(jnp.float32)
        frame = self._frame(new, self._noisy_v(new, k_noise))
        critic = self._critic(new)
        obs = {"actor": jnp.concatenate([state.obs["actor"][1:], frame[None]], axis=0),
               "critic": critic, "dynamics": self._dynamics(new)}
        metrics.update(physics_fault=bad.astype(jnp.float32), episode_length=new.t.astype(jnp.float32))
        stepped = State(pipeline_state=new, obs=obs, reward=reward, done=done, metrics=metrics,
                        info={"truncation": truncation, "terminal_critic": critic})
        fresh = self._observe_reset(self._initial(k_reset, new.steps_total))
        return _auto_reset(stepped, fresh, done > 0)


def _auto_reset(stepped: State, fresh: State, done) -> State:
    """Replace ended episodes by ``fresh``, keeping this step's reward, done, metrics, info
    and ``obs["dynamics"]`` (the pre-reset target of this transition)."""
    pick = lambda a, b: jnp.where(done, a, b)
    pipeline = jax.tree.map(pick, fresh.pipeline_state, stepped.pipeline_state)
    obs = {"actor": pick(fresh.obs["actor"], stepped.obs["actor"]),
           "critic": pick(fresh.obs["critic"], stepped.obs["critic"]),
           "dynamics": stepped.obs["dynamics"]}
    return stepped.replace(pipeline_state=pipeline, obs=obs)


#: Toy envs by name (``dhal_jax.envs.make("toy_...")`` dispatches here).
TOY_ENVS = {"toy_hybrid": ToyHybridEnv}


def make_toy(name: str, **overrides) -> ToyHybridEnv:
    """Build toy env ``name`` with ``ToyConfig`` field overrides."""
    check(name in TOY_ENVS, f"unknown toy env {name!r}; choose one of {', '.join(TOY_ENVS)}")
    return TOY_ENVS[name](replace_checked(ToyConfig(), **overrides))
