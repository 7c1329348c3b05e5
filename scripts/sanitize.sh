#!/usr/bin/env bash
# The whole test suite under AddressSanitizer and UndefinedBehaviorSanitizer, in ./build-sanitize (Debug
# information, -O1). Too slow for CI's 25 minutes on 2 cores; run it before a release and state its result.
# Usage: ./scripts/sanitize.sh [ctest arguments...]
# The Vulkan driver (Mesa lavapipe) and the loader are not instrumented. Leak checking is off: LeakSanitizer
# cannot see through the driver's own allocator caches, and every Vulkan handle of ours is RAII (the validation
# layer reports leaked handles at device destruction, and the suite runs under it).
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build-sanitize -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
  -DDPOD_SANITIZE=ON > /dev/null
cmake --build build-sanitize -j"$(nproc)"
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ctest --test-dir build-sanitize --output-on-failure "$@"
