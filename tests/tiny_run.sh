# Sourced by the training fault tests (kill_checkpoint.sh, device_lost.sh): a fresh WORKDIR and a tiny
# training run of 2 steps on the given objects, whose checkpoint the test then resumes.
# Usage: tiny_run DPOD OBJECTS_DIR WORKDIR MODEL
tiny_run() {
  local dpod=$1 objects=$2 work=$3 out=$4
  rm -rf "$work"
  mkdir -p "$work"
  "$dpod" train --models "$objects" --size 64x48 --width 4 --head-width 8 --batch 1 --steps 2 --out "$out" \
    > "$work/first.log" 2>&1 || { cat "$work/first.log"; echo "FAIL: the first run"; exit 1; }
}
