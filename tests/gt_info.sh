#!/usr/bin/env bash
# dpod gt-info reproduces BOP's scene_gt_info.json of the real LM-O scene from the GT poses: px_count_all
# within 2% and every bbox_obj side within 2 px for at least 99% of the instances, and --masks writes a mask
# and a visible mask per instance. Skipped (77) without ../shared.
# Usage: gt_info.sh DPOD SHARED_DIR WORK_DIR
set -euo pipefail
dpod=$1 shared=$2 work=$3
lmo=$shared/datasets/lmo
[ -f "$lmo/test/000002/scene_gt_info.json" ] || { echo "skipped: no $lmo (../shared is absent)"; exit 77; }
rm -rf "$work" && mkdir -p "$work"
"$dpod" gt-info --dataset "$lmo" --out "$work/scene_gt_info.json" --masks | tee "$work/out.txt"
pct=$(sed -n 's/.*every bbox_obj side within 2 px: \([0-9.]*\)%.*/\1/p' "$work/out.txt")
awk -v p="${pct:-0}" 'BEGIN { exit !(p >= 99) }' || { echo "FAIL: agreement ${pct:-?}% < 99%"; exit 1; }
instances=$(sed -n 's/^wrote .*(\([0-9]*\) images, \([0-9]*\) instances).*/\2/p' "$work/out.txt")
[ "$(ls "$work/mask" | wc -l)" -eq "$instances" ] && [ "$(ls "$work/mask_visib" | wc -l)" -eq "$instances" ] ||
  { echo "FAIL: expected $instances masks of each kind"; exit 1; }
echo "ok: ${pct}% of the instances agree with BOP's scene_gt_info.json; $instances masks of each kind"
