#!/usr/bin/env bash
# The weights policy (assets/README.md): the only binary files in git are the shipped models (assets/*.dpod),
# one checkpoint per training run in progress (runs/NAME/*.ckpt) and the fuzzers' regression inputs.
# Usage: check_binaries.sh SOURCE_DIR   (exit 77, a skip, outside a git checkout)
set -euo pipefail
cd "$1"
git rev-parse --is-inside-work-tree > /dev/null 2>&1 || { echo "skipped: $1 is not a git checkout"; exit 77; }
binaries=$(comm -23 <(git ls-files | sort) <(git grep -I -l -e '' | sort))
bad=0
for f in $binaries; do
  case "$f" in
    assets/*/*) echo "$f: binary below assets/ (only shipped models, assets/*.dpod)"; bad=$((bad + 1)) ;;
    assets/*.dpod | tests/fuzz/corpus/*) ;;
    runs/*/*/*) echo "$f: runs/ holds one folder per run, with its checkpoint only"; bad=$((bad + 1)) ;;
    runs/*/*.ckpt) ;;
    *) echo "$f: a binary file outside the shipped models, run checkpoints and fuzz inputs"; bad=$((bad + 1)) ;;
  esac
done
for run in $(printf '%s\n' $binaries | grep '^runs/' | cut -d/ -f2 | sort | uniq -d); do
  echo "runs/$run: more than one checkpoint"; bad=$((bad + 1))
done
[ $bad -eq 0 ] || { echo "FAIL: $bad binary files against the weights policy"; exit 1; }
echo "ok: $(printf '%s\n' $binaries | grep -c .) binary files, all shipped models, run checkpoints or fuzz inputs"
