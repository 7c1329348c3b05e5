#!/usr/bin/env bash
# The public API as a user gets it: `cmake --install` into a fresh prefix, examples/ configured against it
# with find_package(dpod) and built in a fresh folder, and examples/detect run on a synthetic image of the
# bundled demo objects. It must print the poses that `dpod detect --json` gives for the same image.
# With PYTHON given, the installed Python module imports from the prefix too.
# Usage: install_example.sh BUILD_DIR SOURCE_DIR WORK_DIR [PYTHON]
set -euo pipefail
build=$1 src=$2 work=$3 python=${4:-}
rm -rf "$work" && mkdir -p "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }

cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
[ -f "$work/prefix/include/dpod/dpod.h" ] || fail "the header was not installed"
[ -f "$work/prefix/lib/cmake/dpod/dpodConfig.cmake" ] || fail "the CMake package was not installed"
ls "$work/prefix/lib/"libdpod.so* > /dev/null || fail "libdpod was not installed"
# The installed header stands alone: nothing of Vulkan, Eigen, OpenCV or the runtime.
! grep -E '#include *[<"](vulkan|Eigen|opencv|runtime/|pipeline/|renderer/)' "$work/prefix/include/dpod/dpod.h" ||
  fail "the public header includes internals"

cmake -S "$src/examples" -B "$work/example" -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_BUILD_TYPE=Release \
  > "$work/configure.log" || { cat "$work/configure.log"; fail "examples/ does not configure"; }
cmake --build "$work/example" -j2 > "$work/build.log" 2>&1 || { cat "$work/build.log"; fail "examples/ does not build"; }

"$build/dpod" synth --models "$src/assets/objects" --out "$work/synth" --count 1 --size 160x128 --seed 21 \
  --min-distance 400 --max-distance 550 > /dev/null
mkdir -p "$work/rgb" && cp "$work/synth/000000_image.png" "$work/rgb/000000.png"
# LineMOD's intrinsics scaled to 160x128, which dpod synth renders with.
fx=143.1029 fy=152.9521 cx=81.3147 cy=64.5469
echo "{\"cx\": $cx, \"cy\": $cy, \"fx\": $fx, \"fy\": $fy, \"width\": 160, \"height\": 128}" > "$work/camera.json"
# A sanitized build (scripts/sanitize.sh): the example is not instrumented but libdpod is, and the ASan
# runtime must then be loaded first (without it the example crashed at start-up, before any of our code).
preload=$(ldd "$work/example/detect" | awk '/libasan\.so/ {print $3; exit}')
LD_PRELOAD=${preload:-} "$work/example/detect" "$src/assets/demo.dpod" "$work/rgb/000000.png" $fx $fy $cx $cy |
  tee "$work/example.out"
"$build/dpod" detect --model "$src/assets/demo.dpod" --image "$work/rgb/000000.png" --camera "$work/camera.json" \
  --json "$work/detect.json" > /dev/null

# The example's lines against the JSON: object, confidence, t and R to the printed digits.
python3 - "$work/example.out" "$work/detect.json" << 'PY'
import json, sys
lines = [l.split() for l in open(sys.argv[1]) if l.startswith("obj ")]
dets = json.load(open(sys.argv[2]))["images"][0]["detections"]
assert lines and len(lines) == len(dets), (len(lines), len(dets))
for l, d in zip(lines, dets):
    assert int(l[1]) == d["obj_id"], (l, d["obj_id"])
    assert abs(float(l[4]) - d["confidence"]) <= 6e-4, (l[4], d["confidence"])
    assert all(abs(float(l[6 + i]) - d["cam_t_m2c"][i]) <= 0.06 for i in range(3)), (l, d["cam_t_m2c"])
    assert all(abs(float(l[10 + i]) - d["cam_R_m2c"][i]) <= 6e-5 for i in range(9)), (l, d["cam_R_m2c"])
print("ok: %d detections as dpod detect gives them" % len(lines))
PY
# A missing model is one line on stderr and exit 1, not a crash.
rc=0
LD_PRELOAD=${preload:-} "$work/example/detect" "$work/none.dpod" "$work/rgb/000000.png" $fx $fy $cx $cy 2> "$work/err" || rc=$?
[ $rc -eq 1 ] && [ "$(wc -l < "$work/err")" -eq 1 ] && grep -q "none.dpod" "$work/err" ||
  { cat "$work/err"; fail "a missing model: exit $rc"; }
if [ -n "$python" ]; then
  LD_PRELOAD=${preload:-} PYTHONPATH="$work/prefix/lib/python3/dist-packages" "$python" -c \
    "import dpod, sys; assert dpod.__file__.startswith('$work/prefix'), dpod.__file__; print('import dpod', dpod.__version__, 'from', dpod.__file__)" ||
    fail "the installed Python module does not import from the prefix"
fi
echo "ok: the installed example builds with find_package(dpod) and detects as dpod detect does"
