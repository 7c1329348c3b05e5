#!/usr/bin/env bash
# A training run killed with SIGKILL at any moment, also while it writes its checkpoint (here after every
# step), leaves a checkpoint that loads and resumes: checkpoints are written beside the old one and renamed
# into place (runtime/network_file.cpp). Four kills at random moments of the training loop.
# Usage: kill_checkpoint.sh DPOD OBJECTS_DIR WORKDIR
set -euo pipefail
dpod=$1 objects=$2 work=$3
out=$work/killed.dpod
source "$(dirname "$0")/tiny_run.sh"
tiny_run "$dpod" "$objects" "$work" "$out"
for i in 1 2 3 4; do
  log=$work/run$i.log
  "$dpod" train --out "$out" --resume --steps 1000000 --checkpoint-minutes 0.00001 > "$log" 2>&1 &
  pid=$!
  # Wait until the loop runs (the models are prepared first), then kill somewhere in a step or a save.
  for _ in $(seq 1 600); do
    grep -q "step [0-9]*/1000000" "$log" && break
    kill -0 $pid 2> /dev/null || break
    sleep 0.05
  done
  sleep "0.$((RANDOM % 10))$((RANDOM % 10))"
  kill -9 $pid 2> /dev/null || { cat "$log"; echo "FAIL: run $i ended before it was killed"; exit 1; }
  wait $pid 2> /dev/null || true
  # The checkpoint left behind must load: --steps 1 is behind it, so the run only loads and saves it.
  if ! "$dpod" train --out "$out" --resume --steps 1 > "$work/check$i.log" 2>&1; then
    cat "$work/check$i.log"
    echo "FAIL: the checkpoint left by kill $i does not resume"
    exit 1
  fi
  echo "kill $i: $(tr '\r' '\n' < "$log" | grep -o "step [0-9]*/" | tail -1) -> checkpoint resumes"
done
echo "ok: 4 kills, every checkpoint resumed"
