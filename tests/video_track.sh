#!/usr/bin/env bash
# dpod detect --video on a video the test renders itself (tests/render_video.cpp: two demo objects turning and
# drifting along a known trajectory, MJPG): one JSON line per frame, the overlay video, and the per-frame ADD
# of detection alone, of detection + refiner, and with --track (each frame's refiner starting from the
# previous frame's pose). Tracking must not do worse than starting from each frame's detection.
# Usage: video_track.sh DPOD RENDER_VIDEO ASSETS_DIR WORK_DIR
set -euo pipefail
dpod=$1 tool=$2 assets=$3 work=$4
rm -rf "$work" && mkdir -p "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }
frames=40
"$tool" make "$assets/objects" "$work/video.avi" "$work/gt.jsonl" $frames
# LineMOD's intrinsics scaled to 160x128, as render_video renders with.
echo '{"cx": 81.3153, "cy": 64.5464, "fx": 143.10285, "fy": 152.95211, "width": 160, "height": 128}' > "$work/camera.json"
common=(--model "$assets/demo.dpod" --video "$work/video.avi" --camera "$work/camera.json")
refiner=(--refiner "$assets/demo-refiner.dpod")
"$dpod" detect "${common[@]}" --json "$work/detect.jsonl" 2> "$work/detect.err"
"$dpod" detect "${common[@]}" --refine 3 "${refiner[@]}" --out "$work/overlay.mp4" > "$work/refine.jsonl" 2> "$work/refine.err"
"$dpod" detect "${common[@]}" --refine 3 "${refiner[@]}" --track --json "$work/track.jsonl" 2> "$work/track.err"
"$dpod" detect "${common[@]}" --refine 1 "${refiner[@]}" --track --json "$work/track1.jsonl" 2> "$work/track1.err"
for run in detect refine track track1; do
  [ "$(wc -l < "$work/$run.jsonl")" -eq $frames ] || fail "$run: expected $frames JSON lines"
  grep -q "^$frames frames, .*frames/s$" "$work/$run.err" || { cat "$work/$run.err"; fail "$run: no summary line"; }
  echo "$run: $(tail -1 "$work/$run.err")"
done
[ "$("$tool" count "$work/overlay.mp4")" -eq $frames ] || fail "the overlay video does not hold $frames frames"
"$tool" score "$assets/objects" "$work/gt.jsonl" "$work/detect.jsonl" "$work/refine.jsonl" "$work/track.jsonl" \
  "$work/track1.jsonl" | tee "$work/score.txt"
pct() { sed -n "s/^run $1 .*(\([0-9.]*\)%).*/\1/p" "$work/score.txt"; }
echo "correct at 0.1d: detection $(pct 1)%, refined $(pct 2)%, tracked $(pct 3)%, tracked with 1 iteration $(pct 4)%"
awk -v d="$(pct 1)" -v r="$(pct 2)" -v t="$(pct 3)" 'BEGIN { exit !(d >= 50 && r >= 75 && t >= r && t >= 90) }' ||
  fail "accuracy below the floors (detection >= 50%, refined >= 75%, tracked >= refined and >= 90%)"
# Under --track every object after the first frame starts from its last pose (it was found with confidence).
tracked=$(grep -o '"tracked":true' "$work/track.jsonl" | wc -l)
[ "$tracked" -ge $(( (frames - 1) * 2 * 9 / 10 )) ] || fail "only $tracked object-frames tracked"
! grep -q '"tracked":true' "$work/refine.jsonl" || fail "a pose marked tracked without --track"

# Bad input: one line and exit 1, or a usage error (exit 2).
expect() {
  local want=$1 pattern=$2; shift 2
  local rc=0
  "$dpod" detect "$@" > /dev/null 2> "$work/err" || rc=$?
  [ $rc -eq "$want" ] && grep -q -- "$pattern" "$work/err" || { cat "$work/err"; fail "$*: exit $rc, wanted $want and '$pattern'"; }
}
expect 1 "video not found: $work/none.avi" --model "$assets/demo.dpod" --video "$work/none.avi" --camera "$work/camera.json"
echo "not a video" > "$work/bad.avi"
expect 1 "cannot open video $work/bad.avi" --model "$assets/demo.dpod" --video "$work/bad.avi" --camera "$work/camera.json"
echo '{"cx": 160, "cy": 120, "fx": 500, "fy": 500, "width": 320, "height": 240}' > "$work/camera320.json"
expect 1 "frame 0 is 160x128 but .*camera320.json describes 320x240" "${common[@]/$work\/camera.json/$work/camera320.json}"
expect 2 "--track needs --refine" "${common[@]}" --track
expect 2 "give one of --image" --model "$assets/demo.dpod" --camera "$work/camera.json"
echo "ok: --video writes a JSON line per frame and the overlay video; --track $(pct 3)% against $(pct 2)%"
