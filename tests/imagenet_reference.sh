#!/usr/bin/env bash
# The import is correct: `dpod import-onnx` of ../shared's ImageNet MobileNetV2 and `dpod run` over the 1,000
# ImageNet samples (centre crop 87.5%, bilinear resize to 224x224, (pixel - 128) / 128) reproduce the reference
# top-1 (859) and top-5 (974) of ../shared/pretrained/SOURCE.md to within 5 images each.
# Usage: imagenet_reference.sh DPOD SHARED_DIR WORK_DIR. Exits 77 (skipped) without ../shared.
set -euo pipefail
dpod=$1 shared=$2 work=$3
onnx=$shared/pretrained/mobilenet_v2_1.0_224_imagenet.onnx
images=$shared/backgrounds/imagenet-samples
if [ ! -f "$onnx" ] || [ ! -d "$images" ]; then
  echo "SKIPPED: needs $onnx and $images (../shared is absent)"
  exit 77
fi
mkdir -p "$work"
"$dpod" import-onnx "$onnx" --out "$work/mobilenet_v2.dpod" --mean 128 --std 128
"$dpod" run "$work/mobilenet_v2.dpod" --image "$images" --crop 0.875 --top 5 > "$work/mobilenet_v2_top5.txt"
# The class of an image is the rank of its WNID among the sorted WNIDs, + 1 (class 0 is TensorFlow's background).
ls "$images" | sed 's/_.*//' | sort -u | awk '{print $1, NR}' > "$work/wnid_class.txt"
awk -v ref1=859 -v ref5=974 '
  NR == FNR { cls[$1] = $2; next }
  NF == 1 { split($1, a, "_"); want = cls[a[1]]; k = 0; n++; next }
  { k++; if ($1 == want) { if (k == 1) top1++; top5++ } }
  END {
    printf "%d images: top-1 %d (reference %d), top-5 %d (reference %d)\n", n, top1, ref1, top5, ref5
    d1 = top1 - ref1; d5 = top5 - ref5
    if (n != 1000 || d1 > 5 || d1 < -5 || d5 > 5 || d5 < -5) { print "FAILED: more than 5 images off"; exit 1 }
  }' "$work/wnid_class.txt" "$work/mobilenet_v2_top5.txt"
