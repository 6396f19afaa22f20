#!/usr/bin/env bash
# One resumable training chunk on the device GPU (docs/training.md).
#   bash experiments/train_chunk.sh RUN_NAME SECONDS [key=value ...]
# Resumes runs/RUN_NAME from carried/RUN_NAME.tgz when present, trains for at most SECONDS
# (then stops; the last checkpoint survives), packs the run into $OUT/RUN_NAME.tgz.
# With the workplace's device tool: keep `.whl/` and `carried/` out of git (.git/info/exclude),
# copy the returned archive to carried/RUN_NAME.tgz, and name both in the call's carry list.
# An archive over 16 MiB must be split (split -b 15m) to come back; join with cat.
set -u
name=$1; seconds=$2; shift 2
. experiments/device_setup.sh || exit 1
mkdir -p runs
if [ -f "carried/$name.tgz" ]; then
  tar xzf "carried/$name.tgz" -C runs
  timeout --signal=INT "$seconds" python3 -m dhal_jax.train --resume "runs/$name" "$@"
else
  # small, movable checkpoints: only the latest, without the env batch (docs/training.md)
  timeout --signal=INT "$seconds" python3 -m dhal_jax.train --preset paper --out "runs/$name" \
    keep_checkpoints=1 checkpoint_env_state=false "$@"
fi
echo "train exit: $?"
tar czf "/tmp/$name.tgz" -C runs "$name"
if [ "$(stat -c %s "/tmp/$name.tgz")" -gt 15000000 ]; then   # the device returns files <= 16 MiB
  split -b 15m -d "/tmp/$name.tgz" "$OUT/$name.tgz.part"    # join: cat NAME.tgz.part* > NAME.tgz
else
  cp "/tmp/$name.tgz" "$OUT/"
fi
ls -la "$OUT"
