#!/usr/bin/env bash
# Physics variants for the training-speed target (docs/benchmarks.md), one JSON each in
# $OUT/sweep_<envs>_<name>.json; on a GPU machine after experiments/device_setup.sh:
#   bash experiments/speed_sweep.sh [ENVS [NAME ...]]   # default: 8192 base iter3 ls4 iter3_ls4
# Raw MJX physics only (bench env --physics-only), nominal model, same run = same card.
set -u
envs=${1:-8192}
shift || true
[ $# -gt 0 ] || set -- base iter3 ls4 iter3_ls4
[ -n "${PYTHONPATH:-}" ] || { . experiments/device_setup.sh || exit 1; }
variant() {  # NAME -> EnvConfig overrides of that variant
  case "$1" in
    base)      echo "" ;;
    iter3)     echo "solver_iterations=3" ;;
    ls4)       echo "solver_ls_iterations=4" ;;
    iter3_ls4) echo "solver_iterations=3 solver_ls_iterations=4" ;;
    ls2)       echo "solver_ls_iterations=2" ;;
    cg4_ls4)   echo "solver=cg solver_iterations=4 solver_ls_iterations=4" ;;
    cg8_ls4)   echo "solver=cg solver_iterations=8 solver_ls_iterations=4" ;;
    lean)      bash experiments/train_speed.sh --overrides lean | sed 's/env\.//g' ;;   # the same pairs
    ls4_lean)  echo "solver_ls_iterations=4 $(variant lean)" ;;
    *) echo "unknown variant $1 (base, iter3, ls4, iter3_ls4, ls2, cg4_ls4, cg8_ls4, lean, ls4_lean)" >&2; return 2 ;;
  esac
}
for n in "$@"; do
  spec=$(variant "$n") || exit 2
  # shellcheck disable=SC2086  # the overrides are words
  python3 -m dhal_jax.bench env --physics-only --envs "$envs" --steps 50 $spec >"$OUT/sweep_${envs}_$n.json" \
    && python3 -c "import json,sys; r=json.load(open(sys.argv[1]))['results'][0]; print(sys.argv[2], r['envs'], round(r['physics_steps_per_s']))" "$OUT/sweep_${envs}_$n.json" "$n"
done
