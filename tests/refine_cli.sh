#!/usr/bin/env bash
# dpod refine end to end on a tiny BOP-layout dataset built here (one synthetic image, its camera):
#   - every row of the results CSV comes back, in order, with its ids, score and time column;
#   - a pose the refiner cannot take (the object behind the camera) is reported and left exactly as it was;
#   - an object the refiner does not know passes unchanged;
#   - --split reads another split folder (BOP's train_pbr, images named .jpg) to the same poses;
#   - a row whose image is missing fails with a message naming the image, and writes no output.
# Usage: refine_cli.sh DPOD REFINER OBJECTS_DIR WORK_DIR
set -euo pipefail
dpod=$1 refiner=$2 objects=$3 work=$4
rm -rf "$work" && mkdir -p "$work/data/test/000001/rgb"

"$dpod" synth --models "$objects" --out "$work/synth" --count 1 --size 64x48 --seed 11 > /dev/null
cp "$work/synth/000000_image.png" "$work/data/test/000001/rgb/000000.png"
cat > "$work/data/test/000001/scene_camera.json" << 'EOF'
{"0": {"cam_K": [80.0, 0.0, 31.5, 0.0, 80.0, 23.5, 0.0, 0.0, 1.0], "depth_scale": 1.0},
 "5": {"cam_K": [80.0, 0.0, 31.5, 0.0, 80.0, 23.5, 0.0, 0.0, 1.0], "depth_scale": 1.0},
 "6": {"cam_K": [80.0, 0.0, 31.5, 0.0, 80.0, 23.5, 0.0, 0.0, 1.0], "depth_scale": 1.0}}
EOF
cat > "$work/in.csv" << 'EOF'
scene_id,im_id,obj_id,score,R,t,time
1,0,1,0.9,1 0 0 0 1 0 0 0 1,10 -5 450,0.25
1,0,2,0.8,0 -1 0 1 0 0 0 0 1,0 0 -400,0.25
1,0,77,0.7,1 0 0 0 1 0 0 0 1,1 2 500,0.25
EOF

out=$("$dpod" refine --refiner "$refiner" --dataset "$work/data" --in "$work/in.csv" --out "$work/out.csv" \
      --models "$objects" --iterations 2)
echo "$out"
fail() { echo "FAIL: $*" >&2; exit 1; }
grep -q "refined 1 poses (2 iterations; 1 of objects the refiner does not know" <<< "$out" ||
  fail "expected 1 refined pose and 1 unknown object"
grep -q "1 poses left as they were" <<< "$out" || fail "the pose behind the camera was not reported"

[ "$(wc -l < "$work/out.csv")" -eq 4 ] || fail "expected a header and 3 rows in out.csv"
head -1 "$work/out.csv" | grep -qx "scene_id,im_id,obj_id,score,R,t,time" || fail "header changed"
row() { sed -n "$(($1 + 1))p" "$2"; }
# Column k of row n, numbers normalised by awk so that 1 and 1.0 compare equal.
field() { row "$1" "$2" | awk -F, -v k="$3" '{ n = split($k, a, " "); s = ""; for (i = 1; i <= n; ++i)
          s = s sprintf("%.6g ", a[i]); print s }'; }
for n in 1 2 3; do
  for k in 1 2 3 4; do
    [ "$(field $n "$work/in.csv" $k)" = "$(field $n "$work/out.csv" $k)" ] || fail "row $n column $k changed"
  done
done
for n in 2 3; do  # behind the camera; unknown object: R and t exactly as they came
  for k in 5 6; do
    [ "$(field $n "$work/in.csv" $k)" = "$(field $n "$work/out.csv" $k)" ] || fail "row $n column $k changed"
  done
done
[ "$(field 1 "$work/in.csv" 6)" != "$(field 1 "$work/out.csv" 6)" ] || fail "row 1 was not refined"
# BOP's time is per image: the refinement's time is added to every row of the image.
awk -F, 'NR > 1 && $7 <= 0.25 { bad = 1 } END { exit bad }' "$work/out.csv" || fail "time not increased"

# The same image where BOP keeps PBR renders (train_pbr/SCENE/rgb/IM.jpg), read with --split: the same
# refined poses. (OpenCV reads the PNG bytes by their content, whatever the name.)
mkdir -p "$work/pbr/train_pbr" && cp -r "$work/data/test/000001" "$work/pbr/train_pbr/"
mv "$work/pbr/train_pbr/000001/rgb/000000.png" "$work/pbr/train_pbr/000001/rgb/000000.jpg"
"$dpod" refine --refiner "$refiner" --dataset "$work/pbr" --split train_pbr --in "$work/in.csv" \
  --out "$work/out_pbr.csv" --models "$objects" --iterations 2 > /dev/null
for n in 1 2 3; do
  for k in 1 2 3 4 5 6; do
    [ "$(field $n "$work/out.csv" $k)" = "$(field $n "$work/out_pbr.csv" $k)" ] || fail "--split: row $n column $k"
  done
done
if msg=$("$dpod" refine --refiner "$refiner" --dataset "$work/pbr" --in "$work/in.csv" --out "$work/out3.csv" \
         --models "$objects" 2>&1); then
  fail "the missing test/ split was accepted"
fi
grep -q "pbr/test/000001/scene_camera.json" <<< "$msg" || fail "the error does not name the test/ split: $msg"

# Image 5 has a camera but no image file; image 6 is not a PNG.
echo "not a png" > "$work/data/test/000001/rgb/000006.png"
for im in 5 6; do
  printf 'scene_id,im_id,obj_id,score,R,t,time\n1,%d,1,0.9,1 0 0 0 1 0 0 0 1,10 -5 450,0.25\n' $im \
    > "$work/bad.csv"
  rm -f "$work/out2.csv"
  if msg=$("$dpod" refine --refiner "$refiner" --dataset "$work/data" --in "$work/bad.csv" \
           --out "$work/out2.csv" --models "$objects" 2>&1); then
    fail "image $im was accepted"
  fi
  echo "$msg"
  grep -q "000001/rgb/00000$im.png" <<< "$msg" || fail "the error does not name image $im"
  [ ! -e "$work/out2.csv" ] || fail "wrote an output after an error"
done
echo "PASS"
