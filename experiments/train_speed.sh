#!/usr/bin/env bash
# End-to-end training-speed variants for the 0.25 s/iteration target (docs/benchmarks.md),
# all in one command on one warm GPU machine (same card = comparable), one JSON each in
# $OUT/train_<name>.json; after experiments/device_setup.sh, or standalone:
#   bash experiments/train_speed.sh [NAME ...]     # default: base wide wide_bf16
# Every variant runs `python -m dhal_jax.bench train --preset paper --iterations 5`; `base`
# (the paper preset as trained) is the baseline. `wide` = the same 98,304 env steps per
# iteration as 8192 envs x 12 steps with 4 line-search iterations (docs/benchmarks.md, physics
# sweep); `wide_bf16` adds bfloat16 matmuls in the learner and the policy
# (JAX_DEFAULT_MATMUL_PRECISION, a process-wide JAX setting); `wide_dt10` halves the physics
# substeps (sim_dt 0.01 x 2 at the same 50 Hz control: a coarser world, a candidate only);
# `wide_dt10_bf16` is both.
set -u
[ -n "${PYTHONPATH:-}" ] || { . experiments/device_setup.sh || exit 1; }
variant() {  # NAME -> env-var prefix and TrainConfig overrides of that variant
  case "$1" in
    base)      echo "" ;;
    wide)      echo "num_envs=8192 num_steps=12 env.solver_ls_iterations=4" ;;
    wide_bf16) echo "JAX_DEFAULT_MATMUL_PRECISION=bfloat16 num_envs=8192 num_steps=12 env.solver_ls_iterations=4" ;;
    bf16)      echo "JAX_DEFAULT_MATMUL_PRECISION=bfloat16" ;;
    wide_dt10) echo "num_envs=8192 num_steps=12 env.solver_ls_iterations=4 env.sim_dt=0.01 env.decimation=2" ;;
    wide_dt10_bf16) echo "JAX_DEFAULT_MATMUL_PRECISION=bfloat16 $(variant wide_dt10)" ;;
    *) echo "unknown variant $1 (base, wide, wide_bf16, bf16, wide_dt10, wide_dt10_bf16)" >&2; return 2 ;;
  esac
}
[ $# -gt 0 ] || set -- base wide wide_bf16
for n in "$@"; do
  spec=$(variant "$n") || exit 2
  envs=(); args=()
  for w in $spec; do case "$w" in JAX_*) envs+=("$w") ;; *) args+=("$w") ;; esac; done
  env "${envs[@]}" python3 -m dhal_jax.bench train --preset paper --iterations 5 "${args[@]}" \
    >"$OUT/train_$n.json" || { echo "$n failed" >&2; continue; }
  python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(sys.argv[2], 'iteration_s', round(r['iteration_s'],3), 'rollout_s', round(r['rollout_s'],3), 'learner_share', round(r['learner_share'],2), 'compile_s', round(r['compile_s']))" "$OUT/train_$n.json" "$n"
done
