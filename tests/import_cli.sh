#!/usr/bin/env bash
# dpod import-onnx and dpod run refuse bad input with one line and a non-zero exit: a file that is not ONNX,
# a truncated ONNX file, a missing image folder, an unreadable image (skipped, named, exit 1); and train
# --encoder refuses an .onnx that does not state its input convention (with ../shared's MobileNetV2 only).
# Usage: import_cli.sh DPOD SHARED_DIR WORK_DIR
set -uo pipefail
dpod=$1 shared=$2 work=$3
rm -rf "$work" && mkdir -p "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }
# expect_refusal NAME PATTERN CMD...: CMD must exit non-zero, print one line on stderr matching PATTERN.
expect_refusal() {
  local name=$1 pattern=$2
  shift 2
  "$@" > "$work/$name.out" 2> "$work/$name.err" && fail "$name: exit status 0"
  grep -q -- "$pattern" "$work/$name.err" || fail "$name: stderr does not say '$pattern': $(cat "$work/$name.err")"
  [ "$(grep -c . "$work/$name.err")" -le 2 ] || fail "$name: more than one line of error: $(cat "$work/$name.err")"
  echo "ok: $name: $(tail -1 "$work/$name.err")"
}
printf 'not a model\n' > "$work/text.onnx"
expect_refusal not_onnx "text.onnx: not an ONNX model" "$dpod" import-onnx "$work/text.onnx" --out "$work/x.dpod"
expect_refusal no_file "cannot open" "$dpod" import-onnx "$work/missing.onnx" --out "$work/x.dpod"
expect_refusal bad_std "--std must be positive" "$dpod" import-onnx "$work/text.onnx" --out "$work/x.dpod" --std 0
onnx=$shared/pretrained/mobilenet_v2_1.0_224_imagenet.onnx
if [ -f "$onnx" ]; then
  head -c 1000000 "$onnx" > "$work/cut.onnx"
  expect_refusal truncated "cut.onnx" "$dpod" import-onnx "$work/cut.onnx" --out "$work/x.dpod"
  "$dpod" import-onnx "$onnx" --out "$work/m.dpod" --mean 128 --std 128 > /dev/null || fail "import of $onnx"
  expect_refusal no_images "no such file or folder" "$dpod" run "$work/m.dpod" --image "$work/none"
  mkdir -p "$work/images" && printf 'junk' > "$work/images/a.jpg"
  cp "$shared/backgrounds/imagenet-samples/n01440764_tench.JPEG" "$work/images/b.jpg"
  "$dpod" run "$work/m.dpod" --image "$work/images" --top 1 > "$work/run.out" 2> "$work/run.err"
  [ $? -eq 1 ] || fail "run over a folder with an unreadable image: exit status is not 1"
  grep -q "a.jpg: cannot read the image, skipped" "$work/run.err" || fail "the unreadable image is not named"
  grep -q "^b.jpg$" "$work/run.out" && grep -q "^1 " "$work/run.out" || fail "the readable image (a tench: class 1) is not classified"
  echo "ok: run skips and names an unreadable image, classifies the other"
  expect_refusal encoder_convention "does not record its input convention" "$dpod" train \
    --models "$shared/datasets/lmo/models" --encoder "$onnx" --out "$work/t.dpod" --steps 1
else
  echo "(../shared absent: the MobileNetV2 cases were skipped)"
fi
echo "all import/run refusals as expected"
