"""The training config: ``TrainConfig``, its presets, ``key=value`` overrides and ``config.json``.

``key=value`` overrides address ``TrainConfig`` fields; dotted keys reach the nested env and
learner configs (``env.scene=slope``, ``learner.num_modes=3``). ``PRESETS`` hold the paper's
setting (Sec. IV, appendix table), the recipe (also on the rough scene), a CPU smoke run and the
toy hybrid system.
``config_json`` writes a resolved config, ``config_from_dict`` reads one back; ``core_dict``
is what a resumed run must match (all but ``RESUMABLE``).
"""

import dataclasses
import json
from typing import Any, Optional

from dhal_jax.learner import LearnerConfig
from dhal_jax.config_utils import ConfigError, check, fields_dict, parse_value, replace_checked, to_dict

#: Fields that may change when resuming a run (everything else must match the checkpoint).
RESUMABLE = ("iterations", "chunk", "checkpoint_every", "keep_checkpoints", "tensorboard", "devices",
             "checkpoint_env_state", "wandb_project")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    preset: str = "toy"
    env_name: str = "toy_hybrid"
    num_envs: int = 16              # total over all devices
    num_steps: int = 16             # rollout steps per iteration (paper: 24)
    iterations: int = 20
    chunk: int = 5                  # iterations per jitted scan (host logs between chunks)
    checkpoint_every: int = 10      # iterations; also at the end
    keep_checkpoints: int = 3
    # False: checkpoints hold zeros for the env batch (~37 kB per skateboard env otherwise),
    # so a run packs small enough to move between machines; resuming then restarts every
    # env from a fresh reset (learner, key and iteration exact; the env batch is not).
    checkpoint_env_state: bool = True
    # Warm start: a run or checkpoint dir whose policy parameters (networks of the same
    # architecture, for the same observations) replace the fresh ones; optimiser states,
    # learning rate and iteration start fresh. "" = random initialisation.
    init_from: str = ""
    seed: int = 0
    devices: int = 1                # data-parallel devices (the CLI defaults to all local ones)
    tensorboard: bool = True
    wandb_project: str = ""         # Weights & Biases project to log to ("" = off; the wandb extra)
    env: Any = None                 # the env's config (EnvConfig, or ToyConfig for toy envs)
    learner: Any = None             # LearnerConfig

    def __post_init__(self):
        check(self.num_envs > 0, f"num_envs must be > 0, got {self.num_envs}")
        check(self.num_steps > 0, f"num_steps must be > 0, got {self.num_steps}")
        check(self.iterations >= 0, f"iterations must be >= 0, got {self.iterations}")
        check(self.chunk >= 1, f"chunk must be >= 1, got {self.chunk}")
        check(self.checkpoint_every >= 1, f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
        check(self.keep_checkpoints >= 1, f"keep_checkpoints must be >= 1, got {self.keep_checkpoints}")
        check(self.devices >= 1, f"devices must be >= 1, got {self.devices}")
        check(self.num_envs % self.devices == 0,
              f"num_envs ({self.num_envs}) must be divisible by devices ({self.devices})")

    @property
    def steps_per_iteration(self) -> int:
        return self.num_envs * self.num_steps


# The recipe (docs/training.md): the paper's method with the named departures that make
# one from-scratch run ride - the four push-stance terms (Sec. III-C asks for the stance,
# the paper's table has no term for it), the automaton's mode-balance term from iteration
# 1250 (on from the start, it kept the policy from finding the stance), a wide batch of the
# same 98,304 steps per iteration, bfloat16 networks, 4 line-search iterations.
_RECIPE = dict(env_name="skateboard", num_envs=8192, num_steps=12, iterations=2500,
               chunk=10, checkpoint_every=50,
               env={"solver_ls_iterations": 4,
                    "rewards": {"push_feet_ground": 1.0, "push_stance": 1.0,
                                "push_feet_distance": 1.8, "push_joint_pos": 1.2}},
               learner={"mode_balance_coef": 0.1, "mode_balance_start": 1250, "compute_dtype": "bfloat16"})

#: The preset of ``train`` and ``experiments/recipe.py`` without ``--preset``: the recipe on rough
#: ground, which beat the flat recipe in every scenario (docs/training.md).
DEFAULT_PRESET = "recipe_rough"

#: Presets: TrainConfig fields plus ``env`` / ``learner`` override dicts.
PRESETS = {
    # Paper Sec. IV / appendix: 4096 envs x 24 steps, the paper's learner settings.
    "paper": dict(env_name="skateboard", num_envs=4096, num_steps=24, iterations=5000,
                  chunk=10, checkpoint_every=50, env={}, learner={}),
    "recipe": _RECIPE,
    # rough-ground robustness for the slope, step and uneven scenarios; the paper trained on flat
    # ground. Without the trunk-floor pair (touched only in falls, which the tilt limits end) the
    # rough env step is 1.4-1.6x as fast on a CPU: the trunk against the height field is its costliest pair.
    "recipe_rough": dict(_RECIPE, env={**_RECIPE["env"], "scene": "rough", "contact_pairs_off": ("trunk-floor",)}),
    # recipe_rough on obstacles of the test scenes' size: the slope's 6 m of 10 degree ramp (the
    # rough patches' ramps run 1.8 m) and a vertical box step of 1-2 cm (the height field's steps
    # rise over a 0.1 m cell, a ramp to a wheel), where recipe_rough misses its targets; and
    # stiffer foot contacts: at MuJoCo's default a stamping foot sinks 3-5 cm, which decides the
    # step scenario and the C MuJoCo uneven ground (docs/results.md); and MJX's 20 deepest of the
    # course's 41 contact slots, the same world while at most 20 touch (the shipped policy there:
    # at most 18), with 94 constraint rows instead of 178 (docs/benchmarks.md).
    "recipe_course": dict(_RECIPE, env={**_RECIPE["env"], "scene": "course", "contact_pairs_off": ("trunk-floor",),
                                        "foot_ground_timeconst": 0.01, "max_contacts": 20}),
    # Runs the real MJX world end to end on a 2-core CPU in a few minutes.
    "smoke": dict(env_name="skateboard", num_envs=8, num_steps=24, iterations=6, chunk=2,
                  checkpoint_every=4, env={}, learner={"num_minibatches": 2, "num_epochs": 2}),
    # The toy hybrid system with a small learner (fast tests).
    "toy": dict(env_name="toy_hybrid", num_envs=32, num_steps=16, iterations=40, chunk=2,
                checkpoint_every=10, env={"episode_steps": 50},
                learner=dict(num_minibatches=2, num_epochs=2, selector_hidden=(32, 16),
                             latent_dim=4, encoder_frame_features=8, encoder_channels=(8, 4),
                             encoder_hidden=16, decoder_hidden=(32,), actor_hidden=(64, 64),
                             critic_hidden=(64, 64), learning_rate=1e-3)),
}


def env_defaults(env_name: str):
    """Default config of env ``env_name`` (``ToyConfig`` for toy envs, else ``EnvConfig``)."""
    from dhal_jax.envs import make
    try:
        return make(env_name).config
    except ConfigError:
        raise
    except ValueError as e:  # unknown env name
        raise ConfigError(str(e)) from None


def make_env(cfg: TrainConfig):
    from dhal_jax.envs import make
    return make(cfg.env_name, **fields_dict(cfg.env))


def _set_path(cfg, path: list, text: str, full_key: str):
    """Return ``cfg`` with the dotted ``path`` set from the string ``text``."""
    names = {f.name for f in dataclasses.fields(cfg)}
    head = path[0]
    if head not in names:
        raise ConfigError(f"unknown key {full_key!r}")
    current = getattr(cfg, head)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"unknown key {full_key!r}")
        return replace_checked(cfg, **{head: _set_path(current, path[1:], text, full_key)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"key {full_key!r} is a group; set one of its fields ({full_key}.NAME=...)")
    try:
        value = parse_value(text, current)
    except ConfigError as e:
        raise ConfigError(f"{full_key}: {e}") from None
    return replace_checked(cfg, **{head: value})


def parse_overrides(items) -> dict:
    """``["a=1", "env.b=x"]`` -> ``{"a": "1", "env.b": "x"}``."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        check(bool(sep) and bool(key), f"expected key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def apply_overrides(cfg, overrides: dict):
    """``cfg`` (TrainConfig, or any config dataclass) with dotted ``key=text`` overrides applied."""
    for key, text in overrides.items():
        cfg = _set_path(cfg, key.split("."), text, key)
    return cfg


def build_config(preset: str, overrides: Optional[dict] = None, devices: Optional[int] = None) -> TrainConfig:
    """Resolved ``TrainConfig`` of ``preset`` with string ``overrides`` applied."""
    check(preset in PRESETS, f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    p = dict(PRESETS[preset])
    overrides = dict(overrides or {})
    env_name = overrides.pop("env_name", p.pop("env_name"))
    env_over, learner_over = p.pop("env"), p.pop("learner")
    env_cfg = replace_checked(env_defaults(env_name), **env_over)
    learner_cfg = replace_checked(LearnerConfig(), **learner_over)
    cfg = TrainConfig(preset=preset, env_name=env_name, env=env_cfg, learner=learner_cfg, **p)
    if devices is not None:
        overrides["devices"] = str(devices)
    return apply_overrides(cfg, overrides)


def _from_dict(default, data: dict, where: str):
    """Rebuild a config dataclass from its ``to_dict`` form (tuples from lists, nesting)."""
    unknown = set(data) - {f.name for f in dataclasses.fields(default)}
    check(not unknown, f"unknown {where} key(s) in saved config: {', '.join(sorted(unknown))}")
    values = {}
    for f in dataclasses.fields(default):
        if f.name not in data:
            continue
        current, value = getattr(default, f.name), data[f.name]
        if dataclasses.is_dataclass(current):
            check(isinstance(value, dict), f"{where}.{f.name} must be a group of keys, got {value!r}")
            value = _from_dict(current, value, f"{where}.{f.name}")
        else:
            value = _saved_value(current, value, f"{where}.{f.name}")
        values[f.name] = value
    return dataclasses.replace(default, **values)


def _saved_value(current, value, name: str):
    """``value`` from a saved config as the type of the default ``current`` (tuples from
    lists); ConfigError naming a value of another kind."""
    kinds = ((bool, "a boolean", lambda v: isinstance(v, bool)),
             (int, "an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
             (float, "a number", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)),
             (str, "a string", lambda v: isinstance(v, str)),
             (tuple, "a list", lambda v: isinstance(v, (list, tuple))))
    for kind, words, fits in kinds:
        if isinstance(current, kind):
            check(fits(value), f"{name} must be {words}, got {value!r}")
            break
    if isinstance(current, tuple):
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    return float(value) if isinstance(current, float) else value


def config_from_dict(data: dict) -> TrainConfig:
    """Inverse of ``to_dict(TrainConfig)`` (``config.json``, checkpoint meta)."""
    base = TrainConfig(env=env_defaults(data["env_name"]), learner=LearnerConfig())
    return _from_dict(base, data, "train")


def config_json(cfg: TrainConfig) -> str:
    """The text of a run's ``config.json`` (also what ``--print-config`` prints)."""
    return json.dumps(to_dict(cfg), indent=2) + "\n"


def core_dict(cfg: TrainConfig) -> dict:
    """The part of a config that a checkpoint must match (everything but ``RESUMABLE``)."""
    d = to_dict(cfg)
    for k in RESUMABLE:
        d.pop(k)
    return d
