#!/usr/bin/env bash
# On the host, after a device command of device_train.sh: join the returned parts of
# NAME.tgz, unpack the run into runs/NAME, keep the archive as carried/NAME.tgz (carry it
# into the next `start NAME` to resume exactly) and draw its curves (docs/img/NAME_curves.png).
#   bash experiments/fetch_run.sh FILES_AT NAME [NAME ...]
set -eu
at=$1; shift
for name in "$@"; do
  ls "$at/$name.tgz"* >/dev/null 2>&1 || { echo "error: no $name.tgz in $at" >&2; exit 2; }
  mkdir -p runs carried
  cat "$at/$name.tgz"* >"carried/$name.tgz.tmp"
  tar tzf "carried/$name.tgz.tmp" >/dev/null || { echo "error: $name.tgz is damaged" >&2; rm -f "carried/$name.tgz.tmp"; exit 2; }
  mv "carried/$name.tgz.tmp" "carried/$name.tgz"
  tar xzf "carried/$name.tgz" -C runs
  echo "runs/$name: checkpoints $(ls "runs/$name/checkpoints" | tr '\n' ' ')"
  python -m dhal_jax.io.plots "runs/$name" --out "docs/img/${name}_curves.png"
done
