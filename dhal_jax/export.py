"""Export the deployable DHAL controller to ONNX (paper Sec. IV, Fig. 3c).

Deployment needs only the automaton (mode selector), the per-mode encoders (their mean
``mu``) and the actor; the deterministic controller (``learner.act(..., deterministic=True)``) is

    p      = softmax(f_DHA(history))                mode = argmax p        (eqs. 4-5)
    z      = mu_mode(history)                       (the selected mode's encoder mean, eq. 6)
    action = mean of the actor's distribution on [z, newest frame]   (Beta mean, a in [-h, h])

and the joint targets are ``robot.DEFAULT_POSE + robot.ACTION_SCALE * action`` (PD gains
``robot.KP``, ``robot.KD``).

``policy.onnx`` is converted by jax2onnx from the flax modules the learner runs. Input
``history``: float32 (B, H, F), the actor's observation window, oldest frame first (frame
layout ``envs.observations.FRAME_LAYOUT``). Outputs: ``action`` float32 (B, A), ``mode``
int32 (B,) (0-based: mode 1 of the paper is 0), ``mode_probs`` float32 (B, K). The graph
computes in float32 whatever the training compute dtype (``learner.compute_dtype``);
the model's metadata ``dhal_jax`` is a JSON object with the sizes, frame layout, joint
names, default pose, action scale, PD gains and control period. Every export is run in
onnxruntime against the JAX policy on random histories before the file is written.

CLI: ``python -m dhal_jax.export [--checkpoint RUN] [--out policy.onnx]`` (default: the
shipped policy); it needs the ``export`` extra (``pip install 'dhal_jax[export]'``).
"""

import dataclasses
import json
import logging
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dhal_jax.config_utils import ConfigError, OneLineParser
from dhal_jax.envs import robot
from dhal_jax.runtime import configure_process
from dhal_jax.envs.observations import FRAME_LAYOUT

FORMAT = "dhal_jax.policy.onnx/1"
METADATA_KEY = "dhal_jax"
INPUTS = ("history",)
OUTPUTS = ("action", "mode", "mode_probs")
#: The export's own check: largest |ONNX - JAX| action allowed on the random histories.
CHECK_ATOL = 1e-4
CHECK_HISTORIES = 64


def require_export_extra() -> None:
    """ConfigError (one line) unless jax2onnx and onnxruntime import."""
    try:
        import jax2onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as err:
        raise ConfigError(f"ONNX export needs jax2onnx and onnxruntime ({err}); "
                          "install them with pip install 'dhal_jax[export]'") from None


def deployed_policy(params, learner_config):
    """``history (B, H, F) -> (action, mode, mode_probs)``: the deterministic controller of
    ``learner.act`` in float32 (module docstring)."""
    from dhal_jax.models.automaton import greedy_mode
    from dhal_jax.models.networks import DHALNetwork

    if learner_config.actor_input != "dhal":
        raise ValueError(f"only the DHAL actor can be exported (this policy has actor_input="
                         f"{learner_config.actor_input!r})")
    # float32 graph; the matmul encoder convolution (same parameters as nn.Conv) converts exactly
    cfg = dataclasses.replace(learner_config, compute_dtype="float32", encoder_conv="matmul")
    net = DHALNetwork(params.obs_spec, cfg)
    variables = {"params": jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), params.network)}

    def policy(history):
        logits = net.apply(variables, history, method=DHALNetwork.mode_logits)
        onehot = greedy_mode(logits)
        dist = net.apply(variables, history, None, onehot, method=DHALNetwork.policy)
        return (dist.env_action(dist.deterministic()), jnp.argmax(logits, axis=-1).astype(jnp.int32),
                jax.nn.softmax(logits, axis=-1))

    return policy


def export_meta(params, learner_config, env_config=None) -> dict:
    """The JSON metadata of an exported policy (module docstring)."""
    spec = params.obs_spec
    meta = {
        "format": FORMAT, "inputs": list(INPUTS), "outputs": list(OUTPUTS),
        "num_modes": learner_config.num_modes, "history": spec.history, "frame": spec.frame,
        "frame_layout": [list(item) for item in FRAME_LAYOUT], "action": spec.action,
        "policy": learner_config.policy, "action_bound": learner_config.action_bound,
        "trained_compute_dtype": learner_config.compute_dtype, "graph_dtype": "float32",
        "joint_names": list(robot.JOINT_NAMES), "default_pose": robot.DEFAULT_POSE.tolist(),
        "action_scale": robot.ACTION_SCALE, "kp": robot.KP, "kd": robot.KD,
    }
    if env_config is not None and hasattr(env_config, "control_dt"):
        meta.update(control_dt=env_config.control_dt, cycle_period_s=env_config.cycle_period_s)
    return meta


def onnx_model(params, learner_config, env_config=None):
    """The ``onnx.ModelProto`` of the controller (batch dimension ``B`` left free)."""
    require_export_extra()
    logging.getLogger("jax2onnx").setLevel(logging.ERROR)   # plugins for libraries we do not use
    logging.getLogger("onnx_ir").setLevel(logging.ERROR)
    from jax.extend.core import jaxpr_as_fun
    from jax2onnx import to_onnx

    spec = params.obs_spec
    batch, = jax.export.symbolic_shape("B")
    history = jax.ShapeDtypeStruct((batch, spec.history, spec.frame), jnp.float32)
    # Traced to plain JAX primitives first: jax2onnx's flax.linen plugins do not cover the
    # mode-vmapped encoders, its lax rules do.
    closed = jax.make_jaxpr(deployed_policy(params, learner_config))(history)
    model = to_onnx(jaxpr_as_fun(closed), [history], model_name="dhal_policy",
                    input_names=list(INPUTS), output_names=list(OUTPUTS))
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(export_meta(params, learner_config, env_config))
    return model


def _session(model_bytes: bytes):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3           # errors only
    return ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])


def check_export(model, params, learner_config, seed: int = 0) -> float:
    """Largest |ONNX - JAX| action on ``CHECK_HISTORIES`` random histories; ValueError when
    it exceeds ``CHECK_ATOL`` or a mode differs (outside near-ties)."""
    spec = params.obs_spec
    history = np.random.default_rng(seed).normal(size=(CHECK_HISTORIES, spec.history, spec.frame))
    history = history.astype(np.float32)
    action, mode, probs = _session(model.SerializeToString()).run(list(OUTPUTS), {"history": history})
    ref_action, ref_mode, ref_probs = (np.asarray(x) for x in
                                       jax.jit(deployed_policy(params, learner_config))(history))
    error = float(np.abs(action - ref_action).max())
    top2 = np.sort(ref_probs, axis=-1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-5
    if not error <= CHECK_ATOL or np.any((mode != ref_mode) & clear):
        raise ValueError(f"the ONNX graph does not reproduce the policy (action error {error:.2e}, "
                         f"{int(np.sum(mode != ref_mode))} modes differ)")
    return error


def export_onnx(path, params, learner_config, env_config=None) -> dict:
    """Write the checked controller of ``params`` to ``path`` (.onnx, atomically); returns
    ``{"exported": path, "check_action_error": ...}``."""
    import onnx

    from dhal_jax.io.files import atomic_path

    path = Path(path)
    if path.suffix != ".onnx":
        raise ValueError(f"export path must end in .onnx, got {path}")
    model = onnx_model(params, learner_config, env_config)
    error = check_export(model, params, learner_config)
    with atomic_path(path) as tmp:
        onnx.save(model, str(tmp))
    return {"exported": str(path), "check_action_error": error}


class OnnxPolicy:
    """An exported ``policy.onnx`` in onnxruntime: ``policy(history)`` with history (H, F) or
    (B, H, F) returns ``{"action", "mode", "mode_probs"}`` (numpy, same leading dims)."""

    def __init__(self, path):
        require_export_extra()
        try:
            self.session = _session(Path(path).read_bytes())
        except Exception as err:  # noqa: BLE001 - onnxruntime raises its own exception types
            raise ValueError(f"cannot read exported policy {path}: {str(err).splitlines()[0]}") from None
        meta = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        self.meta = json.loads(meta) if meta else {}
        if self.meta.get("format") != FORMAT:
            raise ValueError(f"{path} is not a {FORMAT} file (format {self.meta.get('format')!r})")

    def __call__(self, history) -> dict:
        history = np.asarray(history, np.float32)
        want = (self.meta["history"], self.meta["frame"])
        if history.shape[-2:] != want or history.ndim not in (2, 3):
            raise ValueError(f"history must have shape {want} or (B, *{want}), got {history.shape}")
        batch = history[None] if history.ndim == 2 else history
        out = dict(zip(OUTPUTS, self.session.run(list(OUTPUTS), {"history": batch})))
        return {k: v[0] for k, v in out.items()} if history.ndim == 2 else out


def main(argv=None) -> int:
    configure_process()     # XLA flags, before JAX starts a backend
    from dhal_jax.cli import cli_errors, load_skateboard_policy, print_error
    from dhal_jax.io.files import check_writable

    parser = OneLineParser(prog="python -m dhal_jax.export", description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", default=None, help="run dir or checkpoint dir (default: the shipped policy)")
    parser.add_argument("--out", default="policy.onnx", help="output .onnx (default policy.onnx)")
    try:
        args = parser.parse_args(argv)
        check_writable(args.out)
        require_export_extra()
        policy = load_skateboard_policy(args.checkpoint)
        result = export_onnx(args.out, policy.params, policy.learner_config, policy.env_config)
    except cli_errors() as err:
        return print_error(err)
    print(json.dumps({**result, "iteration": policy.iteration}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
