cmake_minimum_required(VERSION 3.22)
project(dpod VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(DPOD_NATIVE "Compile CPU code with -march=native (Eigen baselines, PnP)" ON)
if(DPOD_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers)
# AddressSanitizer and UndefinedBehaviorSanitizer for the whole build (scripts/sanitize.sh runs the suite so).
option(DPOD_SANITIZE "Build with -fsanitize=address,undefined" OFF)
if(DPOD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# libFuzzer targets of the loaders (tests/fuzz; scripts/fuzz.sh builds and runs them), with ASan and UBSan.
option(DPOD_FUZZ "Build the loaders' libFuzzer targets instead of the tests (needs clang)" OFF)
if(DPOD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DPOD_FUZZ needs clang: CC=clang CXX=clang++ cmake ... (Debian: apt install clang)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Vulkan REQUIRED)
find_program(GLSLANG_VALIDATOR NAMES glslangValidator REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)  # CRC-32 of the network file
find_package(OpenMP)
# ONNX's own C++ library reads ONNX models (runtime/onnx_import); it needs protobuf's CMake targets first.
find_package(Protobuf REQUIRED)
find_package(ONNX REQUIRED)

add_subdirectory(shaders)
add_subdirectory(runtime)
add_subdirectory(pose)
add_subdirectory(renderer)
add_subdirectory(apps)

include(CTest)
if(DPOD_FUZZ)
  add_subdirectory(tests/fuzz)
elseif(BUILD_TESTING)
  add_subdirectory(tests)
endif()
