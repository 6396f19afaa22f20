"""Export the deployable DHAL controller to a standalone ``.npz`` with a numpy forward pass.

Deployment (paper Sec. IV, Fig. 3c) needs only the automaton (mode selector), the per-mode
encoders (their mean ``mu``) and the actor; the deterministic controller is

    p      = softmax(f_DHA(history))                mode = argmax p
    z      = mu_mode(history)                       (the selected mode's encoder mean, eq. 6)
    action = mean of the actor's distribution on [z, newest frame]   (Beta mean, a in [-h, h])

and the joint targets are ``robot.DEFAULT_POSE + robot.ACTION_SCALE * action``.

The ``.npz`` holds plain float32 arrays named ``<group>/<layer>/<kernel|bias>`` (encoder
arrays keep the leading mode axis) and ``meta``, a JSON string (sizes, policy type, bound,
encoder strides, PD gains and action mapping). ``numpy_policy(path)`` rebuilds the controller
in float64 numpy with no JAX or flax import.

CLI: ``python -m dhal_jax.export [--checkpoint RUN] --out policy.npz`` (default: the shipped policy).
"""

import json
import re
import sys
from pathlib import Path

import numpy as np

from dhal_jax.config_utils import OneLineParser
from dhal_jax.envs import robot

FORMAT = "dhal_jax.policy/1"
GROUPS = ("selector", "encoders", "actor")
#: Beta shapes are softplus + 1 + 1e-6; samples are kept in [EPS, 1 - EPS] (models/distributions.py).
SHAPE_OFFSET = 1.0 + 1e-6
EPS = 1e-6


def _flatten(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        name = f"{prefix}/{key}" if prefix else key
        if isinstance(value, dict):
            out.update(_flatten(value, name))
        else:
            out[name] = np.asarray(value, np.float32)
    return out


def export_arrays(params, learner_config, env_config=None) -> dict:
    """``{name: array}`` of the deployable controller (``meta`` as a JSON string array)."""
    if learner_config.actor_input != "dhal":
        raise ValueError(f"only the DHAL actor can be exported (actor_input="
                         f"{learner_config.actor_input!r} reads privileged observations)")
    network = dict(params.network)
    arrays = {}
    for group in GROUPS:
        arrays.update(_flatten({group: network[group]}))
    arrays = {k: v for k, v in arrays.items() if not k.startswith("encoders/logvar/")}
    spec = params.obs_spec
    meta = {
        "format": FORMAT,
        "num_modes": learner_config.num_modes, "history": spec.history, "frame": spec.frame,
        "action": spec.action, "latent": learner_config.latent_dim,
        "policy": learner_config.policy, "action_bound": learner_config.action_bound,
        "encoder_strides": list(learner_config.encoder_strides),
        "joint_names": list(robot.JOINT_NAMES), "default_pose": robot.DEFAULT_POSE.tolist(),
        "action_scale": robot.ACTION_SCALE, "kp": robot.KP, "kd": robot.KD,
    }
    if env_config is not None and hasattr(env_config, "control_dt"):
        meta.update(control_dt=env_config.control_dt, cycle_period_s=env_config.cycle_period_s)
    arrays["meta"] = np.array(json.dumps(meta))
    return arrays


def export_policy(path, params, learner_config, env_config=None) -> Path:
    """Write the controller of ``params`` to ``path`` (.npz, written atomically)."""
    from dhal_jax.io.files import atomic_path

    arrays = export_arrays(params, learner_config, env_config)
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"export path must end in .npz, got {path}")
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return path


def load_weights(path) -> tuple:
    """``(weights as float64 arrays, meta dict)`` of an exported ``.npz``."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            weights = {k: np.asarray(data[k], np.float64) for k in data.files if k != "meta"}
    except (OSError, KeyError, ValueError) as err:
        raise ValueError(f"cannot read exported policy {path}: {err}") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file (format {meta.get('format')!r})")
    return weights, meta


def _elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


def _softplus(x):
    return np.logaddexp(0.0, x)


def _layers(weights: dict, prefix: str, kind: str = "Dense") -> list:
    pattern = re.compile(rf"^{re.escape(prefix)}/{kind}_(\d+)/kernel$")
    found = sorted(int(m.group(1)) for k in weights if (m := pattern.match(k)))
    return [f"{prefix}/{kind}_{i}" for i in found]


def _dense(weights: dict, name: str, x, mode=None):
    kernel, bias = weights[f"{name}/kernel"], weights[f"{name}/bias"]
    if mode is not None:
        kernel, bias = kernel[mode], bias[mode]
    return x @ kernel + bias


def _mlp(weights: dict, prefix: str, x):
    """ELU MLP; returns (output, last hidden activation)."""
    layers = _layers(weights, prefix)
    hidden = x
    for name in layers[:-1]:
        hidden = _elu(_dense(weights, name, hidden))
    return _dense(weights, layers[-1], hidden), hidden


def _conv1d(x, kernel, bias, stride: int):
    """VALID 1-D convolution over the time axis: x (T, C), kernel (k, C, O) -> (T', O)."""
    k = kernel.shape[0]
    length = (x.shape[0] - k) // stride + 1
    idx = np.arange(length)[:, None] * stride + np.arange(k)[None, :]
    return np.einsum("lkc,kco->lo", x[idx], kernel) + bias


def _encode(weights: dict, meta: dict, history, mode: int):
    """mu of mode ``mode``'s encoder on one history (H, F) (models/vae.py Encoder)."""
    x = _elu(_dense(weights, "encoders/Dense_0", history, mode))
    for name, stride in zip(_layers(weights, "encoders", "Conv"), meta["encoder_strides"]):
        x = _elu(_conv1d(x, weights[f"{name}/kernel"][mode], weights[f"{name}/bias"][mode], stride))
    x = _elu(_dense(weights, "encoders/Dense_1", x.reshape(-1), mode))
    return _dense(weights, "encoders/mu", x, mode)


def forward(weights: dict, meta: dict, history) -> dict:
    """Deterministic controller on one history (H, F): action, mode, mode_probs, latent, hidden.

    ``hidden`` is the actor's last hidden layer (the t-SNE input of paper Fig. 10).
    """
    history = np.asarray(history, np.float64)
    want = (meta["history"], meta["frame"])
    if history.shape != want:
        raise ValueError(f"history must have shape {want}, got {history.shape}")
    logits, _ = _mlp(weights, "selector", history.reshape(-1))
    probs = np.exp(logits - logits.max())
    probs /= probs.sum()
    mode = int(np.argmax(logits))
    latent = _encode(weights, meta, history, mode)
    out, hidden = _mlp(weights, "actor/MLP_0", np.concatenate([latent, history[-1]]))
    bound = meta["action_bound"]
    if meta["policy"] == "beta":
        alpha, beta = np.split(out, 2)
        unit = np.clip((_softplus(alpha) + SHAPE_OFFSET) /
                       (_softplus(alpha) + _softplus(beta) + 2 * SHAPE_OFFSET), EPS, 1.0 - EPS)
        action = 2.0 * bound * (unit - 0.5)
    else:
        action = np.clip(out, -bound, bound)
    return {"action": action, "mode": mode, "mode_probs": probs, "latent": latent, "hidden": hidden}


def numpy_policy(npz_path):
    """A callable ``history (H, F) -> (action (A,), mode)`` from an exported ``.npz``."""
    weights, meta = load_weights(npz_path)

    def policy(history):
        out = forward(weights, meta, history)
        return out["action"], out["mode"]

    policy.meta = meta
    return policy


def main(argv=None) -> int:
    from dhal_jax.cli import cli_errors, load_skateboard_policy, print_error

    parser = OneLineParser(prog="python -m dhal_jax.export", description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", default=None, help="run dir or checkpoint dir (default: the shipped policy)")
    parser.add_argument("--out", default="policy.npz", help="output .npz (default policy.npz)")
    try:
        args = parser.parse_args(argv)
        policy = load_skateboard_policy(args.checkpoint)
        path = export_policy(args.out, policy.params, policy.learner_config, policy.env_config)
    except cli_errors() as err:
        return print_error(err)
    print(json.dumps({"exported": str(path), "iteration": policy.iteration}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
