#!/usr/bin/env bash
# Installs every Debian 12 package dpod needs and builds it in Release under ./build.
# Usage: ./scripts/setup.sh            (as root, or with sudo available)
#        SKIP_APT=1 ./scripts/setup.sh (build only)
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake pkg-config
  libvulkan-dev mesa-vulkan-drivers vulkan-tools glslang-tools
  libglm-dev libtinygltf-dev nlohmann-json3-dev libstb-dev
  libopencv-dev libeigen3-dev
  zlib1g-dev   # CRC-32 of the network file
  libcli11-dev   # the command line's argument parser
  libgtest-dev googletest
  libonnx-testdata
  libonnx-dev libprotobuf-dev   # ONNX's C++ library: dpod import-onnx
  vulkan-validationlayers   # the tests run under Khronos' validation layer (DPOD_VALIDATION)
  pybind11-dev python3-dev python3-numpy python3-pytest   # the Python module (import dpod) and its tests
  assimp-testmodels   # broken and valid glTF samples for the model-loader tests (optional)
)

if [ "${SKIP_APT:-0}" != "1" ]; then
  SUDO=""
  if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
fi

cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
echo "dpod built: ./build/dpod"
