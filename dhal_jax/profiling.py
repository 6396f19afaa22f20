"""Where a compiled program's device time goes, by named scope (``bench profile``).

A profiler trace (``jax.profiler.trace``) holds one event per device kernel, tagged with
the HLO instruction it runs (stat ``hlo_op``); the compiled program's HLO text gives each
instruction's ``op_name``, the JAX name stack it was traced under (e.g.
``jit(f)/while/body/env_step/physics/step/forward/fwd_position/collision/...``). Summing kernel
time per chain of known scope names gives a breakdown such as
``env_step/physics/.../solve`` or ``ppo_grad``.

Scopes: the trainer's own (``SCOPES``: ``act``, ``env_step``, ``physics``, ``ppo_grad``,
``dynamics_grad``, ``optimizer``, ``prepare_samples``), MJX's (``forward``, ``fwd_position``,
``solve``, ``implicit``, ...), and, inside :func:`label_mjx_stages`, MJX's smooth-dynamics,
collision and constraint stages, which MJX itself does not name.

On a GPU, XLA runs loops as CUDA graphs ("command buffers") whose kernels the profiler does
not see one by one: ``bench profile`` turns them off (``runtime.COMMAND_BUFFER_OFF_FLAG``).
"""

import collections
import contextlib
import functools
import glob
import os
import re
import tempfile

import jax

#: Named scopes of the trainer (training.step.rollout_step, envs.skateboard, training.update).
SCOPES = ("act", "env_step", "physics", "prepare_samples", "gae", "ppo_grad", "dynamics_grad", "optimizer")
#: MJX's own named scopes (mujoco.mjx._src.forward).
MJX_SCOPES = ("step", "forward", "fwd_position", "fwd_velocity", "fwd_actuation", "fwd_acceleration",
              "solve", "implicit", "euler")
#: MJX stages named by :func:`label_mjx_stages`: (module, function).
MJX_STAGES = (("smooth", "kinematics"), ("smooth", "com_pos"), ("smooth", "crb"), ("smooth", "factor_m"),
              ("smooth", "transmission"), ("smooth", "com_vel"), ("smooth", "rne"), ("passive", "passive"),
              ("collision_driver", "collision"), ("constraint", "make_constraint"),
              ("derivative", "deriv_smooth_vel"))
KNOWN = frozenset(SCOPES + MJX_SCOPES + tuple(f for _, f in MJX_STAGES))

_NAME = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+) = ")
_OP_NAME = re.compile(r'metadata=\{[^}]*op_name="([^"]*)"')
_CALLS = re.compile(r"calls=%?([\w.\-]+)")
_COMPUTATION = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+) .*\{\s*$")


def _scoped(fn, name):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with jax.named_scope(name):
            return fn(*args, **kwargs)
    return wrapper


@contextlib.contextmanager
def label_mjx_stages():
    """Trace MJX's smooth, collision and constraint stages under named scopes (restored on
    exit). Only the labels change: MJX's forward pass looks these functions up on their
    modules at trace time, so whatever is traced inside gets the names."""
    import importlib

    saved = []
    for module_name, fn_name in MJX_STAGES:
        module = importlib.import_module(f"mujoco.mjx._src.{module_name}")
        fn = getattr(module, fn_name)
        saved.append((module, fn_name, fn))
        setattr(module, fn_name, _scoped(fn, fn_name))
    try:
        yield
    finally:
        for module, fn_name, fn in saved:
            setattr(module, fn_name, fn)


def op_names(hlo_text: str) -> dict:
    """{HLO instruction name: op_name} of a compiled program's text (``compiled.as_text()``).

    A fusion without an op_name of its own takes the first one inside the computation it
    calls; instructions with neither (e.g. copies of loop state) are left out."""
    own, calls, first_in = {}, {}, {}
    computation = None
    for line in hlo_text.splitlines():
        header = _COMPUTATION.match(line)
        if header:
            computation = header.group(1)
            continue
        name = _NAME.match(line)
        if not name:
            continue
        op = _OP_NAME.search(line)
        if op:
            own[name.group(1)] = op.group(1)
            if computation is not None:
                first_in.setdefault(computation, op.group(1))
        else:
            called = _CALLS.search(line)
            if called:
                calls[name.group(1)] = called.group(1)
    for name, computation in calls.items():
        if computation in first_in:
            own[name] = first_in[computation]
    return own


def scope_label(op_name: str) -> str:
    """The chain of known scope names in ``op_name`` (``"a/b"``), ``"other"`` if none.

    Transformation wrappers count as their scope: ``transpose(jvp(ppo_grad))`` is
    ``ppo_grad``."""
    parts = []
    for part in op_name.split("/"):
        name = re.sub(r"^(?:\w+\()+|\)+$", "", part)
        if name in KNOWN and (not parts or parts[-1] != name):
            parts.append(name)
    return "/".join(parts) or "other"


def _exclusive(events) -> dict:
    """{hlo_op: ns} of one trace line's ``(start, end, op)`` events, each without the time of
    the events nested in it (a CPU ``while`` thunk holds its body's thunks)."""
    out = collections.defaultdict(float)
    stack = []                       # [end, op] of the enclosing events
    for start, end, op in sorted(events, key=lambda e: (e[0], -e[1])):
        while stack and stack[-1][0] <= start:
            stack.pop()
        out[op] += end - start
        if stack:
            out[stack[-1][1]] -= end - start
        stack.append((end, op))
    return out


def kernel_times(xplane_path: str) -> tuple:
    """({hlo_op: exclusive ns}, {line name: ns}) of a trace's events tagged with an HLO op.

    Device planes where the trace has them (a plane's per-op line "XLA Ops" where it has one,
    else its kernel lines), else the host's (the CPU backend's thunks)."""
    from jax.profiler import ProfileData

    planes = list(ProfileData.from_file(xplane_path).planes)
    device = [p for p in planes if p.name.startswith("/device:")]
    per_line = {}
    for plane in device or planes:
        lines = {line.name: [(e.start_ns, e.end_ns, dict(e.stats).get("hlo_op")) for e in line.events]
                 for line in plane.lines}
        lines = {k: [e for e in v if e[2] is not None] for k, v in lines.items()}
        lines = {k: v for k, v in lines.items() if v}
        if "XLA Ops" in lines:
            lines = {"XLA Ops": lines["XLA Ops"]}
        per_line.update({f"{plane.name}:{k}": _exclusive(v) for k, v in lines.items()})
    times = collections.defaultdict(float)
    for ops in per_line.values():
        for op, ns in ops.items():
            times[op] += ns
    return dict(times), {k: sum(v.values()) for k, v in per_line.items()}


def traced_kernel_times(fn, *args, trace_dir: str | None = None) -> tuple:
    """Run ``fn(*args)`` once under the profiler and return ``kernel_times`` of its trace. The
    trace goes to a temporary directory that is removed afterwards, or is kept under
    ``trace_dir`` (viewable in TensorBoard's profile plugin or Perfetto)."""
    with contextlib.ExitStack() as stack:
        out = trace_dir or stack.enter_context(tempfile.TemporaryDirectory(prefix="dhal_trace_"))
        with jax.profiler.trace(out):
            jax.block_until_ready(fn(*args))
        paths = sorted(glob.glob(f"{out}/**/*.xplane.pb", recursive=True), key=os.path.getmtime)
        if not paths:
            raise RuntimeError(f"the profiler wrote no trace under {out}")
        return kernel_times(paths[-1])


def breakdown(times: dict, names: dict, per: float = 1.0) -> dict:
    """Device seconds (divided by ``per``) per scope label, largest first, with the share of
    the total; every prefix of a label is also summed (``"env_step"`` holds
    ``"env_step/physics"``)."""
    leaf = collections.defaultdict(float)
    for op, ns in times.items():
        leaf[scope_label(names.get(op, ""))] += ns
    total = sum(leaf.values())
    nested = collections.defaultdict(float)
    for label, ns in leaf.items():
        parts = label.split("/")
        for i in range(1, len(parts) + 1):
            nested["/".join(parts[:i])] += ns
    rows = sorted(nested.items(), key=lambda kv: -kv[1])
    return {"total_s": total / 1e9 / per,
            "scopes": {k: {"s": ns / 1e9 / per, "share": ns / total if total else 0.0} for k, ns in rows},
            "unlabelled_ops": sum(1 for op in times if op not in names)}


#: The parts of one training iteration (paper Fig. 3): the scope labels each sums, and the
#: labels it leaves out (counted by a finer part).
SPLIT = {
    "physics": (("env_step/physics",), ()),
    "env_other": (("env_step",), ("env_step/physics",)),
    "policy_forward": (("act",), ()),
    "gae": (("prepare_samples/gae",), ()),
    "ppo_epochs": (("ppo_grad", "optimizer", "prepare_samples"), ("prepare_samples/gae",)),
    "dynamics_update": (("dynamics_grad",), ()),
}


def iteration_split(scopes: dict, total_s: float) -> dict:
    """``breakdown``'s scopes grouped into the iteration's parts (``SPLIT``) plus ``other``:
    seconds per iteration and share of the kernel total."""
    out = {}
    for part, (take, leave) in SPLIT.items():
        seconds = sum(scopes.get(k, {"s": 0.0})["s"] for k in take)
        seconds -= sum(scopes.get(k, {"s": 0.0})["s"] for k in leave)
        out[part] = max(seconds, 0.0)
    out["other"] = max(total_s - sum(out.values()), 0.0)
    return {k: {"s": v, "share": v / total_s if total_s else 0.0} for k, v in out.items()}
