#!/usr/bin/env bash
# Fuzzes the loaders: builds their libFuzzer targets (tests/fuzz/fuzz_*.cpp) with clang, AddressSanitizer and
# UndefinedBehaviorSanitizer in ./build-fuzz, then runs each for SECONDS (default 600). Seeds: the committed
# corpus (tests/fuzz/corpus/NAME), plus where present LM-O's models and scene files (../shared, read only)
# and assimp-testmodels' PLY and glTF files. New inputs go to build-fuzz/corpus/NAME; a crash, a leak of the
# limits below or a hang is written to build-fuzz/crashes/NAME/ and stops that target: minimise it, fix the
# loader, and commit the input to tests/fuzz/corpus/NAME, which ctest replays (fuzz.NAME.CorpusReplays).
# Usage: ./scripts/fuzz.sh [SECONDS [TARGET...]]    TARGET: ply gltf network bop_scene camera results_csv onnx
set -uo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(ply gltf network bop_scene camera results_csv onnx)
CC=clang CXX=clang++ cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DDPOD_FUZZ=ON > /dev/null || exit 1
cmake --build build-fuzz -j"$(nproc)" --target $(printf 'fuzz_%s ' "${targets[@]}") || exit 1
shared=${DPOD_SHARED:-../shared}
assimp=/usr/share/assimp/models
status=0
for t in "${targets[@]}"; do
  work=build-fuzz/corpus/$t crashes=build-fuzz/crashes/$t
  mkdir -p "$work" "$crashes"
  seeds=("tests/fuzz/corpus/$t")
  case $t in
    ply) for d in "$shared/datasets/lmo/models_eval" "$assimp/PLY"; do [ -d "$d" ] && seeds+=("$d"); done ;;
    gltf) [ -d "$assimp/glTF2" ] && seeds+=("$assimp/glTF2") ;;
    bop_scene) [ -d "$shared/datasets/lmo/test/000002" ] && seeds+=("$shared/datasets/lmo/test/000002") ;;
    camera) [ -d "$shared/datasets/lmo/models" ] && seeds+=("$shared/datasets/lmo/camera.json" "$shared/datasets/lmo/models/models_info.json") ;;
  esac
  # Only regular files of the seed folders (libFuzzer reads folders itself, but not single files).
  for s in "${seeds[@]}"; do
    if [ -f "$s" ]; then cp "$s" "$work/"; fi
  done
  dirs=()
  for s in "${seeds[@]}"; do [ -d "$s" ] && dirs+=("$s"); done
  # Inputs up to 256 KB, but 16 KB for PLY and BOP scene files: LM-O's seeds are megabytes, and parsing
  # their 256 KB prefixes ran 55 inputs per second; the short prefixes keep the header and first records.
  maxlen=262144
  case $t in ply | bop_scene) maxlen=16384 ;; esac
  echo "== $t: $secs s"
  ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_$t "$work" "${dirs[@]}" -max_total_time="$secs" \
    -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=$maxlen -artifact_prefix="$crashes/" \
    -print_final_stats=1 > "build-fuzz/$t.log" 2>&1
  rc=$?
  grep -E "^(#[0-9]+.*DONE|stat::number_of_executed_units|stat::average_exec_per_sec|stat::peak_rss_mb|SUMMARY|==[0-9]+==ERROR|Test unit written)" "build-fuzz/$t.log"
  [ $rc -eq 0 ] || { echo "!! $t: a finding (exit $rc): build-fuzz/$t.log, $crashes"; status=1; }
done
exit $status
