#!/usr/bin/env bash
# Runs a command and checks both its exit status and its output (ctest's PASS_REGULAR_EXPRESSION alone
# ignores the exit status, so a refusal that printed its line and then exited 0 would pass).
# Usage: expect_exit.sh ok|fail REGEX COMMAND [ARGS...]   (ok: status 0; fail: any non-zero status)
set -u
want=$1 regex=$2
shift 2
out=$("$@" 2>&1)
rc=$?
printf '%s\n' "$out" | tail -5
if [ "$want" = ok ] && [ $rc -ne 0 ]; then echo "FAIL: exit status $rc, expected 0"; exit 1; fi
if [ "$want" = fail ] && [ $rc -eq 0 ]; then echo "FAIL: exit status 0, expected a refusal"; exit 1; fi
if [ $rc -ge 128 ]; then echo "FAIL: killed by signal $((rc - 128))"; exit 1; fi
printf '%s\n' "$out" | grep -Eq -- "$regex" || { echo "FAIL: the output does not match: $regex"; exit 1; }
echo "ok: exit status $rc, output matches"
