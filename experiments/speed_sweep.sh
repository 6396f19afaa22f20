#!/usr/bin/env bash
# Physics variants for the training-speed target (docs/benchmarks.md), one JSON each in
# $OUT/sweep_<name>.json; on a GPU machine after experiments/device_setup.sh:
#   bash experiments/speed_sweep.sh [ENVS]
# Raw MJX physics only (bench env --physics-only), nominal model, same run = same card.
set -u
envs=${1:-8192}
. experiments/device_setup.sh || exit 1
sweep() {  # NAME [EnvConfig overrides ...]
  local name=$1; shift
  python3 -m dhal_jax.bench env --physics-only --envs "$envs" --steps 50 "$@" >"$OUT/sweep_$name.json" \
    && python3 -c "import json,sys; r=json.load(open(sys.argv[1]))['results'][0]; print(sys.argv[2], r['envs'], round(r['physics_steps_per_s']))" "$OUT/sweep_$name.json" "$name"
}
sweep base
sweep iter3 solver_iterations=3
sweep ls4 solver_ls_iterations=4
sweep iter3_ls4 solver_iterations=3 solver_ls_iterations=4
