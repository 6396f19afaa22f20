#!/usr/bin/env bash
# One long training run on a device GPU that outlives a single 10-minute command
# (docs/training.md). The trainer runs in its own process session (setsid) on the warm
# machine; each command waits a while, prints the latest progress and packs a snapshot of the
# run (checkpoint + metrics) into $OUT - every 2 minutes while it waits and at its end - so
# whatever the machine does next, or if the command is stopped at its limit, the run is safe.
#   bash experiments/device_train.sh start  NAME TRAIN_SECONDS WAIT_SECONDS [key=value ...]
#   bash experiments/device_train.sh watch  NAME WAIT_SECONDS
#   bash experiments/device_train.sh finish NAME            # waits for the trainer to stop
# `start` resumes runs/NAME from carried/NAME.tgz when present, or runs/NAME itself when
# an earlier command on the same warm machine left it. TRAIN_SECONDS bounds the
# trainer's wall clock (SIGINT: the running chunk finishes and is checkpointed; periodic
# checkpoints every 50 iterations in case the machine is taken back). With WAIT_SECONDS above
# TRAIN_SECONDS (e.g. `start NAME 500 570 ...`), `start` alone trains, waits for the trainer
# to stop and packs it: one command, no `finish` needed.
set -u
cmd=$1; name=$2; shift 2
run="runs/$name"; log="runs/$name.log"

pack() {  # config, metrics, log and the latest checkpoint as $OUT/NAME.tgz, in 15 MB parts
  local latest                          # when larger (join with cat); TensorBoard files stay
  latest=$(ls "$run/checkpoints" 2>/dev/null | grep -E '^[0-9]+$' | sort -n | tail -n 1)
  tar czf "/tmp/$name.tgz" -C runs "$name.log" "$name/config.json" "$name/metrics.jsonl" \
    ${latest:+"$name/checkpoints/$latest"}
  rm -rf "/tmp/$name.parts"; mkdir -p "/tmp/$name.parts"
  if [ "$(stat -c %s "/tmp/$name.tgz")" -gt 15000000 ]; then
    split -b 15m -d "/tmp/$name.tgz" "/tmp/$name.parts/$name.tgz.part"
  else
    cp "/tmp/$name.tgz" "/tmp/$name.parts/"
  fi
  rm -f "$OUT/$name.tgz"*              # the old snapshot goes only once the new one is whole,
  mv "/tmp/$name.parts/"* "$OUT/"      # so a command stopped at its limit returns a complete one
  ls -la "$OUT"
}

alive() { [ -f "runs/$name.pid" ] && kill -0 "$(cat "runs/$name.pid")" 2>/dev/null; }

wait_for() {  # up to $1 seconds while the trainer lives, printing its progress each minute
  local end=$((SECONDS + $1)) packed=$SECONDS   # and packing a snapshot every 2 minutes
  while alive && [ $SECONDS -lt $end ]; do
    sleep 20
    [ $((SECONDS % 60)) -lt 20 ] && tail -n 1 "$log"
    if [ $((SECONDS - packed)) -ge 120 ]; then pack >/dev/null 2>&1; packed=$SECONDS; fi
  done
  tail -n 4 "$log"
}

case "$cmd" in
  start)
    train_seconds=$1; wait_seconds=$2; shift 2
    . experiments/device_setup.sh || exit 1
    mkdir -p runs
    [ -f "carried/$name.tgz" ] && tar xzf "carried/$name.tgz" -C runs
    if [ -f "$run/config.json" ]; then      # carried in, or left by an earlier command here
      args=(--resume "$run" "$@")
    else
      args=(--preset paper --out "$run" keep_checkpoints=2 checkpoint_every=50 checkpoint_env_state=false "$@")
    fi
    setsid nohup timeout --signal=INT "$train_seconds" python3 -m dhal_jax.train "${args[@]}" \
      >>"$log" 2>&1 </dev/null &
    echo $! >"runs/$name.pid"
    wait_for "$wait_seconds"; pack ;;
  watch)
    wait_for "$1"; pack ;;
  finish)
    while alive; do sleep 5; done
    tail -n 6 "$log"; pack ;;
  *)
    echo "usage: device_train.sh start|watch|finish NAME ..." >&2; exit 2 ;;
esac
