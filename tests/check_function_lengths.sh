#!/usr/bin/env bash
# Thin commands (issue 25): no function in apps/*.cpp longer than MAX_LINES (default 60), counted from the line
# of its opening brace to that of its closing one (scripts/function_lengths.py: a lambda counts toward the
# function it is in; a DPOD_COMMAND lambda is a function of its own). Lists the longer ones and fails.
# Usage: check_function_lengths.sh SOURCE_DIR [MAX_LINES]
set -euo pipefail
cd "$1"
out=$(python3 scripts/function_lengths.py --max "${2:-60}" apps/*.cpp) || { echo "$out"; exit 1; }
echo "$out"
# A parser that stopped finding functions would pass every time.
n=$(sed -n 's/^ok: \([0-9]*\) functions.*/\1/p' <<< "$out")
[ "${n:-0}" -ge 100 ] || { echo "FAIL: only ${n:-0} functions found in apps/*.cpp: is $1 the source tree?"; exit 1; }
