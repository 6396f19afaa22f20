#!/usr/bin/env bash
# End-to-end training-speed variants for the 0.25 s/iteration target (docs/benchmarks.md),
# all in one command on one warm GPU machine (same card = comparable), one JSON each in
# $OUT/train_<name>.json ("+" written "-"); after experiments/device_setup.sh, or standalone:
#   bash experiments/train_speed.sh [NAME ...]     # default: base wide_bf16 wide_dt10_bf16
# Every variant runs `python -m dhal_jax.bench train --preset paper --iterations 5` (each JSON
# also holds its own rollout-only baseline); `base` (the paper preset as trained) is the
# baseline across variants. `wide` = the same 98,304 env steps per iteration as 8192 envs x 12
# steps with 4 line-search iterations (docs/benchmarks.md, physics sweep), `wide16` the same as
# 16384 envs x 6 steps (a 6-step PPO horizon: a candidate only), `big16` twice the steps per
# iteration as 16384 envs x 12 steps in 8 minibatches of the same 24,576 samples (compare its
# `per_98k_s`, seconds per 98,304 env steps); `bf16` computes the
# networks in bfloat16 (learner.compute_dtype: mixed precision, parameters and losses float32);
# `dt10` halves the physics substeps (sim_dt 0.01 x 2 at the same 50 Hz control: a coarser
# world, a candidate only); `conv_xla` runs the encoder convolutions as flax's nn.Conv
# (learner.encoder_conv=xla), the baseline of the default matmul-over-windows ones; `ls2` two
# line-search iterations, `iter3` three Newton iterations (a batch in motion runs all four),
# `cg` the CG solver, `lean` the scene without its rarely touching contact pairs (the three
# shin-deck pairs and trunk-floor: 20 of MJX's 74 constraint rows; a coarser world, a
# candidate only), `flat` the optimisers on raveled parameters
# (learner.flat_optimizer), `graphs` an XLA flag, not a config: while loops and conditionals
# (the scans, MJX's solver loop) also recorded into CUDA graphs, whose default leaves them out
# (each iteration then goes back to the host). Names join with "+":
# wide_dt10_bf16+ls2+flat.
# `train_speed.sh --overrides NAME` only prints NAME's overrides (no GPU needed).
set -u
#: XLA's default command-buffer types plus WHILE and CONDITIONAL (the `graphs` part)
GRAPHS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL
part() {  # one NAME -> its TrainConfig overrides (XLA_FLAGS=... words: flags to add)
  case "$1" in
    base)           echo "" ;;
    wide)           echo "num_envs=8192 num_steps=12 env.solver_ls_iterations=4" ;;
    wide16)         echo "num_envs=16384 num_steps=6 env.solver_ls_iterations=4" ;;
    big16)          echo "num_envs=16384 num_steps=12 env.solver_ls_iterations=4 learner.num_minibatches=8" ;;
    bf16)           echo "learner.compute_dtype=bfloat16" ;;
    dt10)           echo "env.sim_dt=0.01 env.decimation=2" ;;
    ls2)            echo "env.solver_ls_iterations=2" ;;
    iter3)          echo "env.solver_iterations=3" ;;
    cg)             echo "env.solver=cg" ;;
    lean)           echo "env.contact_pairs_off=FR_calf-deck,RR_calf-deck,RL_calf-deck,trunk-floor" ;;
    flat)           echo "learner.flat_optimizer=true" ;;
    conv_xla)       echo "learner.encoder_conv=xla" ;;
    graphs)         echo "XLA_FLAGS=$GRAPHS" ;;
    wide_bf16)      echo "$(part wide) $(part bf16)" ;;
    wide_dt10)      echo "$(part wide) $(part dt10)" ;;
    wide_dt10_bf16) echo "$(part wide_dt10) $(part bf16)" ;;
    *) echo "unknown variant $1 (base, wide, wide16, big16, bf16, dt10, ls2, iter3, cg, lean, flat, conv_xla, graphs, wide_bf16, wide_dt10, wide_dt10_bf16; join with +)" >&2; return 2 ;;
  esac
}
variant() {  # NAME[+NAME...] -> the overrides of all its parts (later ones win)
  local out="" p
  for p in ${1//+/ }; do out="$out $(part "$p")" || return 2; done
  echo "$out"
}
if [ "${1:-}" = --overrides ]; then variant "${2:?--overrides NAME}"; exit; fi
[ -n "${PYTHONPATH:-}" ] || { . experiments/device_setup.sh || exit 1; }
[ $# -gt 0 ] || set -- base wide_bf16 wide_dt10_bf16
for n in "$@"; do
  spec=$(variant "$n") || exit 2
  out="$OUT/train_${n//+/-}.json"    # "+" -> "-": plain file names
  flags="${XLA_FLAGS:-}" overrides=""
  for w in $spec; do
    case "$w" in XLA_FLAGS=*) flags="$flags ${w#XLA_FLAGS=}" ;; *) overrides="$overrides $w" ;; esac
  done
  # shellcheck disable=SC2086  # the overrides are words
  XLA_FLAGS="$flags" python3 -m dhal_jax.bench train --preset paper --iterations 5 $overrides >"$out" \
    || { echo "$n failed" >&2; continue; }
  python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(sys.argv[2], 'iteration_s', round(r['iteration_s'],3), 'per_98k_s', round(98304/r['train_env_steps_per_s'],3), 'rollout_s', round(r['rollout_s'],3), 'learner_share', round(r['learner_share'],2), 'compile_s', round(r['compile_s']))" "$out" "$n"
done
