#!/usr/bin/env bash
# One device command for the 0.25 s/iteration target (docs/benchmarks.md), everything on the
# same warm card: the learner minibatch step with and without learner.flat_optimizer, then
# end-to-end `bench train` variants (train_speed.sh; wide_bf16 first = the baseline), then
# `bench profile` of the last variant (device time per named scope; command buffers off so
# the profiler sees every kernel). JSON under $OUT. After experiments/device_setup.sh:
#   bash experiments/speed_probe.sh [VARIANT ...]   # default: wide_bf16 wide_dt10_bf16+ls2+flat
# (PROBE_LEARNER=0 skips the learner step, ~1 min, to make room for a third variant;
# PROBE_PROFILE=NAME profiles that variant instead of the last, PROBE_PROFILE=none none)
# (~9 min with the defaults: within one 10-minute device command)
set -u
[ -n "${PYTHONPATH:-}" ] || { . experiments/device_setup.sh || exit 1; }
[ $# -gt 0 ] || set -- wide_bf16 wide_dt10_bf16+ls2+flat
W=$(bash experiments/train_speed.sh --overrides wide_bf16)   # the learner step at the baseline
# shellcheck disable=SC2086  # the overrides are words
[ "${PROBE_LEARNER:-1}" = 0 ] || { timeout 80 python3 -m dhal_jax.bench learner --preset paper --repeats 5 --variant '' \
  --variant learner.flat_optimizer=true $W >"$OUT/learner_flat.json" \
  && python3 -c "import json,sys; [print('learner', r['variant'] or 'as configured', round(r['step_s']*1e3,2), 'ms/step', round(r['vs_baseline'],2)) for r in json.load(open(sys.argv[1]))['variants']]" "$OUT/learner_flat.json"; }
for v in "$@"; do timeout 170 bash experiments/train_speed.sh "$v"; done
last="${PROBE_PROFILE:-${*: -1}}"; [ "$last" = none ] && exit 0
P=$(bash experiments/train_speed.sh --overrides "$last") || exit 2
P=$(printf '%s\n' $P | grep -v '^XLA_FLAGS=')    # the profile runs without command buffers
prof="$OUT/profile_${last//+/-}.json"
# shellcheck disable=SC2086
XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=" timeout 200 \
  python3 -m dhal_jax.bench profile --preset paper --iterations 2 $P >"$prof" \
  && python3 -c "
import json, sys
r = json.load(open(sys.argv[1]))
print('profile iteration_s', round(r['iteration_s'], 3), 'kernel_s', round(r['kernel_s_per_iteration'], 3))
for k, v in list(r['scopes'].items())[:30]:
    print(f\"{v['s'] * 1e3:8.1f} ms {v['share'] * 100:5.1f} %  {k}\")" "$prof"
