#!/usr/bin/env bash
# A lost Vulkan device (injected with DPOD_FAULT_DEVICE_LOST_AFTER: every submission after the N-th reports
# VK_ERROR_DEVICE_LOST) ends a training run with one line on stderr and a non-zero exit, not a crash, and
# the run resumes from the checkpoint it last wrote.
# Usage: device_lost.sh DPOD OBJECTS_DIR WORKDIR
set -euo pipefail
dpod=$1 objects=$2 work=$3
out=$work/lost.dpod
source "$(dirname "$0")/tiny_run.sh"
tiny_run "$dpod" "$objects" "$work" "$out"
rc=0
DPOD_FAULT_DEVICE_LOST_AFTER=${DPOD_LOST_AFTER:-400} "$dpod" train --out "$out" --resume --steps 1000000 \
  --checkpoint-minutes 0.00001 > "$work/lost.out" 2> "$work/lost.err" || rc=$?
cat "$work/lost.err"
[ $rc -ne 0 ] || { echo "FAIL: the run with a lost device exited 0"; exit 1; }
[ $rc -lt 128 ] || { echo "FAIL: killed by signal $((rc - 128))"; exit 1; }
[ "$(wc -l < "$work/lost.err")" -eq 1 ] || { echo "FAIL: expected one line on stderr"; exit 1; }
grep -q "the Vulkan device was lost" "$work/lost.err" || { echo "FAIL: the line does not say the device was lost"; exit 1; }
grep -q "step [0-9]*/1000000" "$work/lost.out" || { echo "FAIL: no step ran before the device was lost"; exit 1; }
# The checkpoint written before the loss loads and trains on: --steps beyond it by 2.
step=$("$dpod" train --out "$out" --resume --steps 1 2>&1 | sed -n "s/^resuming .* at step \([0-9]*\)$/\1/p")
[ "${step:-0}" -gt 2 ] || { echo "FAIL: the checkpoint is at step ${step:-?}, not past the first run's 2"; exit 1; }
"$dpod" train --out "$out" --resume --steps $((step + 2)) > "$work/resumed.log" 2>&1 ||
  { cat "$work/resumed.log"; echo "FAIL: the run does not resume after the lost device"; exit 1; }
echo "ok: the lost device ended the run with one line (exit $rc); its checkpoint at step $step resumed to step $((step + 2))"
