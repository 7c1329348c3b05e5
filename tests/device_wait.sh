#!/usr/bin/env bash
# The wait for a submission (runtime/device.cpp) with a short limit, DPOD_FENCE_TIMEOUT_S:
# 1. a run stopped (SIGSTOP) for longer than the limit, then continued, trains on to its end: time spent
#    stopped is not time the device took (an 18-minute pause used to end a run with a timeout, then a crash);
# 2. work that really takes longer than the limit ends the run with one line on stderr and a non-zero exit,
#    not a crash (the buffers still in use by the device are not freed under it).
# Usage: device_wait.sh DPOD OBJECTS_DIR WORKDIR
set -euo pipefail
dpod=$1 objects=$2 work=$3
out=$work/wait.dpod
source "$(dirname "$0")/tiny_run.sh"
tiny_run "$dpod" "$objects" "$work" "$out"

# 1. Paused three times for 4 s with a 3 s limit: each pause most likely lands in a fence wait (the 160x128
# steps spend most of their time in them). The limit leaves room for a loaded machine (ctest -j2 beside a
# training run: at 0.5 s a step's own submission once counted past it).
DPOD_FENCE_TIMEOUT_S=3 "$dpod" train --models "$objects" --size 160x128 --width 8 --head-width 8 --batch 2 \
  --steps 1000000 --checkpoint-minutes 1000 --out "$work/paused.dpod" > "$work/paused.out" 2> "$work/paused.err" &
pid=$!
paused_fail() { cat "$work/paused.err"; echo "FAIL: the run ended during the pauses"; exit 1; }
# Until its first step the run may not have its SIGINT handler yet, and a job started with & by a script
# ignores SIGINT until it installs one: on a loaded machine (ctest -j2 beside a training run) the setup
# took longer than a fixed sleep, the SIGINT below was lost and the run trained on. So wait for a step.
for _ in $(seq 1 600); do
  grep -q "step 1/" "$work/paused.out" 2> /dev/null && break
  kill -0 $pid 2> /dev/null || paused_fail
  sleep 0.5
done
grep -q "step 1/" "$work/paused.out" || { kill -9 $pid; echo "FAIL: no training step within 300 s"; exit 1; }
sleep 1
for i in 1 2 3; do
  kill -STOP $pid 2> /dev/null || paused_fail
  sleep 4
  kill -CONT $pid; sleep 0.7
done
kill -INT $pid 2> /dev/null || paused_fail
# A lost SIGINT would leave the run training for a million steps: give it 300 s to save and exit.
for _ in $(seq 1 600); do
  kill -0 $pid 2> /dev/null || break
  sleep 0.5
done
if kill -0 $pid 2> /dev/null; then kill -9 $pid; echo "FAIL: the run did not end within 300 s of SIGINT"; exit 1; fi
rc=0
wait $pid || rc=$?
cat "$work/paused.err"
[ $rc -eq 130 ] || { echo "FAIL: the paused run exited $rc, not 130 (stopped by SIGINT after the pauses)"; exit 1; }
grep -q "interrupted at step" "$work/paused.out" || { echo "FAIL: the paused run did not end at SIGINT"; exit 1; }

# 2. A limit of 1 ms: the first training step's submission takes longer.
rc=0
DPOD_FENCE_TIMEOUT_S=0.001 "$dpod" train --out "$out" --resume --steps 1000 > "$work/slow.out" 2> "$work/slow.err" ||
  rc=$?
cat "$work/slow.err"
[ $rc -ne 0 ] || { echo "FAIL: the run with a 1 ms limit exited 0"; exit 1; }
[ $rc -lt 128 ] || { echo "FAIL: killed by signal $((rc - 128))"; exit 1; }
[ "$(wc -l < "$work/slow.err")" -eq 1 ] || { echo "FAIL: expected one line on stderr"; exit 1; }
grep -q "did not finish a submission within" "$work/slow.err" ||
  { echo "FAIL: the line does not say the device did not finish"; exit 1; }
echo "ok: a run paused 3 x 4 s under a 3 s limit trained on; a 1 ms limit ended a run with one line (exit $rc)"
