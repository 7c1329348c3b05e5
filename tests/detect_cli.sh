#!/usr/bin/env bash
# dpod detect end to end with the bundled demo model on a folder of synthetic images (dpod synth):
#   - every readable image is detected, written to the JSON and given an overlay;
#   - a corrupt image in the folder is skipped with a message, listed under "skipped", and the exit status
#     is 1 (the others are still done);
#   - a single corrupt --image FILE, or an image of another size than the camera's, fails naming the file;
#   - --refine runs the refiner on the detections, finding its CAD models beside the refiner file.
# Usage: detect_cli.sh DPOD MODEL REFINER OBJECTS_DIR WORK_DIR
set -euo pipefail
dpod=$1 model=$2 refiner=$3 objects=$4 work=$5
rm -rf "$work" && mkdir -p "$work/images"
fail() { echo "FAIL: $*" >&2; exit 1; }

"$dpod" synth --models "$objects" --out "$work/synth" --count 2 --size 160x128 --seed 3 \
  --min-distance 350 --max-distance 600 > /dev/null
cp "$work/synth/000000_image.png" "$work/images/000000.png"
cp "$work/synth/000001_image.png" "$work/images/000001.png"
echo "not a png" > "$work/images/000002.png"
# LineMOD's intrinsics scaled to 160x128, which dpod synth renders with.
cat > "$work/camera.json" << 'EOF'
{"cx": 81.3147, "cy": 64.5469, "fx": 143.1029, "fy": 152.9521, "width": 160, "height": 128}
EOF

status=0
"$dpod" detect --model "$model" --image "$work/images" --camera "$work/camera.json" --out "$work/out" \
  --json "$work/detect.json" > "$work/stdout" 2> "$work/stderr" || status=$?
cat "$work/stdout" "$work/stderr"
[ "$status" -eq 1 ] || fail "expected exit status 1 with a corrupt image in the folder, got $status"
grep -q "skipped: cannot read image .*000002.png" "$work/stderr" || fail "the corrupt image was not named"
grep -q "^2 images, [1-9][0-9]* detections" "$work/stdout" || fail "expected 2 images with detections"
[ -s "$work/out/000000_detect.png" ] && [ -s "$work/out/000001_detect.png" ] || fail "overlays missing"
[ ! -e "$work/out/000002_detect.png" ] || fail "an overlay for the corrupt image"
# The JSON: two images with their detections, one skipped entry.
[ "$(grep -c '"image": ".*images/00000[01].png"' "$work/detect.json")" -eq 2 ] || fail "JSON images"
grep -q '"error": "cannot read image .*000002.png' "$work/detect.json" || fail "JSON skipped entry"
grep -q '"cam_t_m2c"' "$work/detect.json" || fail "JSON has no pose"

if msg=$("$dpod" detect --model "$model" --image "$work/images/000002.png" --camera "$work/camera.json" 2>&1)
then fail "a corrupt single image was accepted"; fi
grep -q "cannot read image .*000002.png" <<< "$msg" || fail "single corrupt image: $msg"

sed 's/"width": 160, "height": 128/"width": 320, "height": 256/' "$work/camera.json" > "$work/camera2.json"
if msg=$("$dpod" detect --model "$model" --image "$work/images/000000.png" --camera "$work/camera2.json" 2>&1)
then fail "an image of another size than the camera's was accepted"; fi
grep -q "000000.png is 160x128 but .*camera2.json describes 320x256 images" <<< "$msg" || fail "size: $msg"

# --refine with the CAD models found from the refiner's recorded paths (relative to the repository root,
# found beside the model file from this other working directory), then a copy of the refiner elsewhere,
# whose models are not found: named, with the way out.
out=$(cd "$work" && "$dpod" detect --model "$model" --image "$work/images/000000.png" \
      --camera "$work/camera.json" --refine 1 --refiner "$refiner")
echo "$out"
grep -q "refine (1 it.)" <<< "$out" || fail "--refine did not run"
mkdir -p "$work/elsewhere" && cp "$refiner" "$work/elsewhere/refiner.dpod"
if msg=$(cd "$work" && "$dpod" detect --model "$model" --image "$work/images/000000.png" \
         --camera "$work/camera.json" --refine 1 --refiner "$work/elsewhere/refiner.dpod" 2>&1)
then fail "a refiner without its CAD models was accepted"; fi
grep -q "CAD model .* not found (nor beside .*elsewhere/refiner.dpod): pass --models DIR" <<< "$msg" ||
  fail "missing CAD models: $msg"
out=$(cd "$work" && "$dpod" detect --model "$model" --image "$work/images/000000.png" \
      --camera "$work/camera.json" --refine 1 --refiner "$work/elsewhere/refiner.dpod" --models "$objects")
grep -q "refine (1 it.)" <<< "$out" || fail "--refine with --models did not run"

# --zoom: a (tiny, 2-step) zoom model trained on object crops re-detects each detection in a crop; with --out
# every crop's overlay is written. A model not trained on crops is refused as a zoom model, and --fill
# outside (0, 2] as a training option.
"$dpod" train --models "$objects" --size 64x64 --fill 0.5:0.8 --width 4 --head-width 8 --batch 2 --steps 2 \
  --out "$work/zoom.dpod" > "$work/zoom_train.log" 2>&1 || { cat "$work/zoom_train.log"; fail "zoom training"; }
rm -rf "$work/zoom_out"
out=$("$dpod" detect --model "$model" --zoom "$work/zoom.dpod" --image "$work/images/000000.png" \
      --camera "$work/camera.json" --out "$work/zoom_out") || fail "detect --zoom: $out"
echo "$out"
grep -q "^zoom .*zoom.dpod: crops 64x64 around each detection, box side x 2.20" <<< "$out" || fail "zoom line"
grep -q "^1 images, [0-9]* detections" <<< "$out" || fail "detect --zoom summary"
[ -s "$work/zoom_out/000000_zoom0.png" ] || fail "no crop overlay written"
if msg=$("$dpod" detect --model "$model" --zoom "$model" --image "$work/images/000000.png" \
         --camera "$work/camera.json" 2>&1); then fail "a whole-image model was taken as a zoom model"; fi
grep -q "demo.dpod: not a zoom model: it was not trained on object crops (dpod train --fill)" <<< "$msg" ||
  fail "not a zoom model: $msg"
[ "$(wc -l <<< "$msg")" -eq 1 ] || fail "the refusal is not one line: $msg"
if msg=$("$dpod" train --models "$objects" --size 64x64 --fill 0:0.8 --steps 1 --out "$work/z2.dpod" 2>&1)
then fail "--fill 0:0.8 was accepted"; fi
grep -q "\-\-fill expects MIN:MAX with 0 < MIN <= MAX <= 2" <<< "$msg" || fail "--fill range: $msg"
echo "PASS"
