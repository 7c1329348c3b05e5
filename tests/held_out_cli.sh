#!/usr/bin/env bash
# dpod train --dataset end to end on a tiny BOP dataset built here (a 50 mm cube, obj 1, in four 64x48
# images of scene 1), and what the evaluations make of the model it writes:
#   - training on the first 2 images (--images 2, one step) records the dataset and the split;
#   - eval and eval-corr then evaluate on the other 2 by default and say "held out";
#   - --images 2 chooses the training images, and they say "NOT held out";
#   - --split names another folder, which this dataset does not have: the error names it.
# Usage: held_out_cli.sh DPOD OBJECTS_DIR WORK_DIR
set -euo pipefail
dpod=$1 objects=$2 work=$3
rm -rf "$work" && mkdir -p "$work/data/test/000001/rgb" "$work/data/models"
fail() { echo "FAIL: $*" >&2; exit 1; }

cat > "$work/data/models/obj_000001.ply" << 'EOF'
ply
format ascii 1.0
element vertex 8
property float x
property float y
property float z
element face 12
property list uchar int vertex_indices
end_header
-25 -25 -25
25 -25 -25
25 25 -25
-25 25 -25
-25 -25 25
25 -25 25
25 25 25
-25 25 25
3 0 2 1
3 0 3 2
3 4 5 6
3 4 6 7
3 0 1 5
3 0 5 4
3 2 3 7
3 2 7 6
3 1 2 6
3 1 6 5
3 0 4 7
3 0 7 3
EOF
cat > "$work/data/models/models_info.json" << 'EOF'
{"1": {"diameter": 86.6, "min_x": -25, "min_y": -25, "min_z": -25, "size_x": 50, "size_y": 50, "size_z": 50}}
EOF
cat > "$work/data/camera.json" << 'EOF'
{"fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48, "depth_scale": 1.0}
EOF
# Any pictures will do for one step: the generator's, as the images the GT is "of".
"$dpod" synth --models "$objects" --out "$work/synth" --count 4 --size 64x48 --seed 3 > /dev/null
gt="" info="" cam=""
for i in 0 1 2 3; do
  cp "$work/synth/00000${i}_image.png" "$work/data/test/000001/rgb/00000${i}.png"
  sep=$([ $i -gt 0 ] && echo , || true)
  gt+="$sep\"$i\": [{\"obj_id\": 1, \"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [$((i * 5)), 0, 400]}]"
  info+="$sep\"$i\": [{\"bbox_obj\": [20, 12, 22, 22], \"bbox_visib\": [20, 12, 22, 22], \"visib_fract\": 1.0}]"
  cam+="$sep\"$i\": {\"cam_K\": [80.0, 0.0, 31.5, 0.0, 80.0, 23.5, 0.0, 0.0, 1.0], \"depth_scale\": 1.0}"
done
echo "{$gt}" > "$work/data/test/000001/scene_gt.json"
echo "{$info}" > "$work/data/test/000001/scene_gt_info.json"
echo "{$cam}" > "$work/data/test/000001/scene_camera.json"

out=$("$dpod" train --dataset "$work/data" --images 2 --out "$work/model.dpod" --size 64x48 --batch 2 \
      --steps 1 --seed 4)
echo "$out"
grep -q "real images: .*data (test), 2 images with 2 instances of the objects, jittered; 1 of 2 per batch" <<< "$out" ||
  fail "train did not report its 2 real images"
[ -e "$work/model.dpod" ] || fail "no model written"

out=$("$dpod" eval --dataset "$work/data" --model "$work/model.dpod" 2> /dev/null)
echo "$out" | head -2
grep -q "2 images after the first 2 per scene" <<< "$out" || fail "eval did not skip the training images"
grep -q "held out from the images it trained on" <<< "$out" || fail "eval did not say held out"
out=$("$dpod" eval --dataset "$work/data" --model "$work/model.dpod" --images 2 2> /dev/null)
grep -q "NOT held out" <<< "$out" || fail "eval on the training images did not say NOT held out"

out=$("$dpod" eval-corr --dataset "$work/data" --model "$work/model.dpod" 2> /dev/null)
echo "$out" | head -2
grep -q "after the first 2 per scene, held out from the images it trained on" <<< "$out" ||
  fail "eval-corr did not evaluate on the held-out images"

if msg=$("$dpod" eval --dataset "$work/data" --model "$work/model.dpod" --split train_pbr 2>&1); then
  fail "a missing split was accepted"
fi
grep -q "data: no train_pbr/ folder" <<< "$msg" || fail "the error does not name the split: $msg"
echo "PASS"
