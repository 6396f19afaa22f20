#!/usr/bin/env bash
# Evaluate several policies/worlds at once on a device GPU (one eval process per job, in
# parallel on the card), each with `python -m dhal_jax.eval --scenario all --episodes 100
# --seed 0`; $OUT/LABEL.json per job (at most 8 come back), progress lines at the end.
# Jobs are separated by `+`: LABEL CHECKPOINT [env.KEY=VALUE ...]
#   bash experiments/device_eval.sh paper10_own runs/paper10 \
#     + shipped_dt10 dhal_jax/assets/policy env.sim_dt=0.01 env.decimation=2 env.solver_ls_iterations=2
# EPISODES and SCENARIO (defaults 100 and all) change every job, e.g. for a quick check.
set -u
. experiments/device_setup.sh >/dev/null || exit 1
export XLA_PYTHON_CLIENT_PREALLOCATE=false
out=${OUT:-/tmp/device_eval}; mkdir -p "$out" /tmp/device_eval_logs
pids=(); labels=()
check_job() {  # LABEL CHECKPOINT [overrides...]: every job is checked before any starts
  [ $# -ge 2 ] || { echo "error: a job needs LABEL CHECKPOINT, got '$*'" >&2; return 1; }
  [ -e "$2" ] || { echo "error: job $1: no checkpoint $2" >&2; return 1; }
}
launch() {  # LABEL CHECKPOINT [overrides...]
  local label=$1 ckpt=$2; shift 2
  python3 -m dhal_jax.eval --checkpoint "$ckpt" --scenario "${SCENARIO:-all}" \
    --episodes "${EPISODES:-100}" --seed 0 --out "$out/$label.json" "$@" \
    >/dev/null 2>"/tmp/device_eval_logs/$label.log" &
  pids+=($!); labels+=("$label")
}
each_job() {  # FUNCTION ARGS...: FUNCTION on each `+`-separated job of ARGS
  local fn=$1 arg job=(); shift
  for arg in "$@" +; do
    if [ "$arg" = + ]; then "$fn" "${job[@]}" || return 1; job=(); else job+=("$arg"); fi
  done
}
each_job check_job "$@" || exit 2
each_job launch "$@"
status=0
for i in "${!pids[@]}"; do
  wait "${pids[$i]}" || status=1
  echo "== ${labels[$i]}"; grep -v Warning "/tmp/device_eval_logs/${labels[$i]}.log" | tail -n 8
done
exit $status
