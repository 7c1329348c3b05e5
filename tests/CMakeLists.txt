# One GoogleTest executable per module folder (tests/runtime, tests/pose, tests/renderer, tests/pipeline,
# tests/apps); tests/support holds the helpers they share (headers only: no executable).
# Tests that need ../shared read DPOD_SHARED and skip with a stated reason when it is absent.
find_package(GTest REQUIRED)
include(GoogleTest)
set(DPOD_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "Read-only datasets beside the project")

# Every test runs under Khronos' validation layer where it is installed (setup.sh installs it): with
# DPOD_VALIDATION=fatal the first message aborts the test that caused it (runtime/validation.h).
find_file(DPOD_VALIDATION_LAYER_JSON VkLayer_khronos_validation.json
          PATHS /usr/share/vulkan/explicit_layer.d /usr/local/share/vulkan/explicit_layer.d NO_DEFAULT_PATH)
if(DPOD_VALIDATION_LAYER_JSON)
  set(DPOD_VALIDATION_DEFAULT ON)
else()
  set(DPOD_VALIDATION_DEFAULT OFF)
endif()
option(DPOD_TEST_VALIDATION "Run the tests under the Vulkan validation layer" ${DPOD_VALIDATION_DEFAULT})
set(DPOD_TEST_ENV "DPOD_SHARED=${DPOD_SHARED_DIR}")
if(DPOD_TEST_VALIDATION)
  list(APPEND DPOD_TEST_ENV "DPOD_VALIDATION=fatal")
else()
  message(STATUS "tests run without the Vulkan validation layer (apt install vulkan-validationlayers)")
endif()
# The kernel families a GPU takes as well as lavapipe's own: the runtime and training suites run again with
# the plain kernels (what devices without fixed-size subgroups get) and with lavapipe at the width dpod does
# not choose: dpod runs lavapipe at 512 bits (subgroups of 16) on an AVX-512 CPU and at 256 (8) elsewhere
# (runtime/vulkan_api.h), so the other one is set here. Each entry: a test-name prefix, then the extra
# environment.
include(CheckCXXSourceRuns)
check_cxx_source_runs("int main() { return __builtin_cpu_supports(\"avx512f\") ? 0 : 1; }" DPOD_CPU_AVX512)
if(DPOD_CPU_AVX512)
  set(DPOD_OTHER_WIDTH "256bit:|LP_NATIVE_VECTOR_WIDTH=256")
else()
  set(DPOD_OTHER_WIDTH "512bit:|LP_NATIVE_VECTOR_WIDTH=512")
endif()
set(DPOD_KERNEL_CONFIGS "plain:|DPOD_CONV=plain,DPOD_TRAIN_PLAIN=1" "${DPOD_OTHER_WIDTH}")

# gtest_discover_tests (CMake 3.25) splits a list-valued ENVIRONMENT into separate arguments, so the GoogleTest
# executables get theirs as one variable, DPOD_TEST_ENV="A=1,B=2", which tests/test_env.cpp sets before main.
string(FIND "${DPOD_SHARED_DIR}" "," DPOD_SHARED_COMMA)
if(NOT DPOD_SHARED_COMMA EQUAL -1)
  message(FATAL_ERROR "DPOD_SHARED_DIR must not contain a comma: ${DPOD_SHARED_DIR}")
endif()
function(dpod_discover TARGET PREFIX EXTRA_ENV FILTER)
  set(ENV_LIST ${DPOD_TEST_ENV} ${EXTRA_ENV})
  string(REPLACE ";" "," ENV_ARG "${ENV_LIST}")
  gtest_discover_tests(${TARGET} TEST_PREFIX "${PREFIX}" TEST_FILTER "${FILTER}" DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "DPOD_TEST_ENV=${ENV_ARG}" TIMEOUT 600)
endfunction()
# The suites the kernel configurations repeat: the runtime's and apps' whole, and of the pipeline's the
# training engine (the trainers and networks; not the detector, refiner and data tests above them).
set(DPOD_KERNEL_FILTER_runtime "*")
set(DPOD_KERNEL_FILTER_apps "*")
set(DPOD_KERNEL_FILTER_pipeline "Trainer.*:TrainTinyNetwork.*:EncoderNet.*:RefinerNet.*:Architectures.*")

file(GLOB DPOD_TEST_DIRS LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(DIR ${DPOD_TEST_DIRS})
  get_filename_component(MODULE ${DIR} NAME)
  if(IS_DIRECTORY ${DIR} AND NOT MODULE STREQUAL "fuzz")
    file(GLOB SOURCES CONFIGURE_DEPENDS ${DIR}/*.cpp)
    if(SOURCES)
      set(T dpod_tests_${MODULE})
      add_executable(${T} ${SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/test_env.cpp)
      target_include_directories(${T} PRIVATE ${CMAKE_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
      # Each module's tests link only that module (and what it needs), so one module's tests build alone.
      set(LIBS dpod_runtime)
      if(MODULE STREQUAL "pose")
        set(LIBS dpod_pose)
      elseif(MODULE STREQUAL "api")
        set(LIBS dpod_lib)  # the public API alone, as a user's program links it
      elseif(MODULE STREQUAL "renderer")
        set(LIBS dpod_renderer dpod_pose)
      elseif(NOT MODULE STREQUAL "runtime")
        set(LIBS dpod_pipeline dpod_renderer dpod_pose dpod_runtime)
      endif()
      target_link_libraries(${T} PRIVATE ${LIBS} GTest::gtest GTest::gtest_main)
      if(MODULE STREQUAL "apps")
        target_link_libraries(${T} PRIVATE dpod_cli)  # the argument parser's tests
      endif()
      if(MODULE STREQUAL "runtime")
        # The ONNX import tests write their graphs with it, the conformance tests read ONNX's test data.
        target_link_libraries(${T} PRIVATE onnx)
      endif()
      dpod_discover(${T} "" "" "*")
      if(DEFINED DPOD_KERNEL_FILTER_${MODULE})
        foreach(CONFIG ${DPOD_KERNEL_CONFIGS})
          string(REPLACE "|" ";" PARTS "${CONFIG}")
          list(GET PARTS 0 PREFIX)
          list(GET PARTS 1 EXTRA)
          string(REPLACE "," ";" EXTRA "${EXTRA}")
          dpod_discover(${T} "${PREFIX}" "${EXTRA}" "${DPOD_KERNEL_FILTER_${MODULE}}")
        endforeach()
      endif()
    endif()
  endif()
endforeach()

# The ONNX import reproduces the reference ImageNet figures of ../shared's MobileNetV2 (skipped without it).
add_test(NAME import_onnx.MobileNetV2ReproducesTheReferenceTop1Top5
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/imagenet_reference.sh $<TARGET_FILE:dpod> ${DPOD_SHARED_DIR}
                 ${CMAKE_BINARY_DIR}/imagenet_reference)
set_tests_properties(import_onnx.MobileNetV2ReproducesTheReferenceTop1Top5 PROPERTIES SKIP_RETURN_CODE 77
                     TIMEOUT 900)

add_test(NAME import_onnx.RefusalsAndRunCli
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/import_cli.sh $<TARGET_FILE:dpod> ${DPOD_SHARED_DIR}
                 ${CMAKE_BINARY_DIR}/import_cli)

# The main job end to end on the bundled model and objects (assets/demo.dpod, assets/objects).
# With --oracle (the maps a perfect network would give, rendered from the true poses) the rest of the
# pipeline (scene render, decoding through the model's tables, RANSAC-PnP, ADD) must get >= 80% of the
# objects of 5 fixed scenes right; the network run and the benchmark must complete and print their tables.
add_test(NAME demo.OracleMapsGiveCorrectPoses
         COMMAND dpod demo --oracle --scenes 5 --seed 11 --min-correct 80 --out ${CMAKE_BINARY_DIR}/demo_oracle.png)
# The network's ID mask with ground-truth (u, v) maps: the mask alone must not be what limits the poses.
add_test(NAME demo.NetworkMaskWithTrueUv
         COMMAND dpod demo --oracle uv --scenes 5 --seed 11 --min-correct 80 --out ${CMAKE_BINARY_DIR}/demo_oracle_uv.png)
add_test(NAME demo.BundledModelRuns COMMAND dpod demo --scenes 2 --seed 11 --out ${CMAKE_BINARY_DIR}/demo_test.png)
# The demo's accuracy with the bundled detector and refiner on default settings, over 40 scenes so that the
# figure it asserts is the model's and not a few lucky scenes': measured 106 of 120 = 88.3% (88.7% over 100
# scenes), asserted >= 85% (102 of 120): four objects of margin. The first 20 scenes alone give 91.7%.
add_test(NAME demo.BundledDetectorAndRefinerAccuracy COMMAND dpod demo --scenes 40 --min-correct 85
         --out ${CMAKE_BINARY_DIR}/demo_40.png)
add_test(NAME bench.RuntimeTable COMMAND dpod bench --scenes 3 --cpu-repeats 1)
# The training-step table runs to its end and names the costliest dispatches with a rate (small preset,
# small images: its speed is not asserted, only that the table is whole).
add_test(NAME bench.TrainTable
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh ok "enc_[a-z0-9_]+ backward +\\| conv2d[a-z_]*\\.comp +\\| [0-9.]+ +\\| [0-9.]+ GFLOP/s"
                 $<TARGET_FILE:dpod> bench train --preset small --steps 1 --size 96x64 --top 40)
set_tests_properties(demo.OracleMapsGiveCorrectPoses demo.NetworkMaskWithTrueUv demo.BundledModelRuns
                     demo.BundledDetectorAndRefinerAccuracy bench.RuntimeTable bench.TrainTable PROPERTIES
                     WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} TIMEOUT 300)
# Settings that fix the network, its tables or its data layout are refused on --resume (they used to be
# ignored silently), before any checkpoint is read.
add_test(NAME train.ResumeRefusesFixedSettings
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--size is fixed by the checkpoint on --resume" $<TARGET_FILE:dpod> train --out ${CMAKE_BINARY_DIR}/no_such_model.dpod --resume --size 64x64)

add_test(NAME train_refiner.ResumeRefusesFixedSettings
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--rot-noise is fixed by the checkpoint on --resume" $<TARGET_FILE:dpod> train-refiner --out ${CMAKE_BINARY_DIR}/no_such_refiner.dpod --resume --rot-noise 5)

# Several crops of one image in a small batch train batch norm on statistics refinement never sees.
add_test(NAME train_refiner.RefusesFewImagesPerBatch
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "leave 2 images per batch.*a batch of at least 32 or 1 crop per image" $<TARGET_FILE:dpod> train-refiner --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_refiner.dpod
                 --batch 8 --crops-per-image 4)

# Real images (--dataset) take the synthetic generator's settings as a mistake, and the split options need
# --dataset; both are refused before any file is read.
add_test(NAME train_refiner.DatasetRefusesSyntheticSettings
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--size is for synthetic data, not --dataset" $<TARGET_FILE:dpod> train-refiner --dataset ${CMAKE_BINARY_DIR}/no_such_dataset --out ${CMAKE_BINARY_DIR}/no_refiner.dpod
                 --size 320x240)

add_test(NAME train_refiner.SplitNeedsDataset
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--images needs --dataset" $<TARGET_FILE:dpod> train-refiner --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_refiner.dpod
                 --images 50)

add_test(NAME train_refiner.MissingDatasetIsNamed
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "no_such_dataset: no test/ folder" $<TARGET_FILE:dpod> train-refiner --dataset ${CMAKE_BINARY_DIR}/no_such_dataset --out ${CMAKE_BINARY_DIR}/no_refiner.dpod
                 --models ${CMAKE_SOURCE_DIR}/assets/objects --steps 1)

# The detector's real images (dpod train --dataset): the same split options, and a real fraction that must
# leave a real image in every batch; refused before any file is read. A missing dataset is named.
add_test(NAME train.SplitNeedsDataset
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--real-fraction needs --dataset" $<TARGET_FILE:dpod> train --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --real-fraction 0.5)

add_test(NAME train.RealFractionLeavesARealImage
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--real-fraction 0.1 of --batch 4 gives no real image per step" $<TARGET_FILE:dpod> train --dataset ${CMAKE_BINARY_DIR}/no_such_dataset --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --batch 4 --real-fraction 0.1)

add_test(NAME train.AllRealRefusesSyntheticSettings
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--backgrounds is for synthetic images, and --real-fraction 1 leaves none" $<TARGET_FILE:dpod> train --dataset ${CMAKE_BINARY_DIR}/no_such_dataset --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --real-fraction 1 --backgrounds ${CMAKE_BINARY_DIR})

add_test(NAME train.MissingDatasetIsNamed
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "no_such_dataset: no test/ folder" $<TARGET_FILE:dpod> train --dataset ${CMAKE_BINARY_DIR}/no_such_dataset --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --models ${CMAKE_SOURCE_DIR}/assets/objects --size 64x48 --batch 2 --steps 1)

# --split names a folder of the dataset (BOP's test, train_pbr, ...): a path is refused, a missing split is
# named, the bop19 targets (test images) need test/, and the trainers' --split needs --dataset.
add_test(NAME eval.SplitIsAFolderName
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--split: a split is a folder name" $<TARGET_FILE:dpod> eval --dataset ${CMAKE_BINARY_DIR} --oracle --split ../test)

add_test(NAME eval.MissingSplitIsNamed
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "no train_pbr/ folder \\(is this a BOP dataset with that split" $<TARGET_FILE:dpod> eval --dataset ${CMAKE_BINARY_DIR} --oracle --split train_pbr)

add_test(NAME eval.Bop19TargetsNeedTheTestSplit
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--targets bop19 lists test images: it needs --split test" $<TARGET_FILE:dpod> eval --dataset ${CMAKE_BINARY_DIR} --oracle --split train_pbr --targets bop19)

add_test(NAME eval.ZoomNeedsAModel
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--zoom expects a zoom model \\(dpod train --fill\\), after --model MODEL" $<TARGET_FILE:dpod> eval --dataset ${CMAKE_BINARY_DIR} --oracle --zoom ${CMAKE_SOURCE_DIR}/assets/demo.dpod)

add_test(NAME eval.ZoomBoxesAreDetectorOrGt
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--zoom-boxes expects detector or gt" $<TARGET_FILE:dpod> eval --dataset ${CMAKE_BINARY_DIR} --model ${CMAKE_SOURCE_DIR}/assets/demo.dpod --zoom ${CMAKE_SOURCE_DIR}/assets/demo.dpod --zoom-boxes all)

add_test(NAME train.SplitOptionNeedsDataset
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--split needs --dataset" $<TARGET_FILE:dpod> train --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --split train_pbr)

# Distractors per image are bounded, and only the synthetic evaluation has them.
add_test(NAME train.DistractorsAreBounded
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--distractors expects 0..64 per image" $<TARGET_FILE:dpod> train --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --size 64x48 --distractors 65)
add_test(NAME train.CanonicalSymmetriesIsZeroOrOne
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--canonical-symmetries expects 0 or 1" $<TARGET_FILE:dpod> train --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/no_model.dpod
                 --size 64x48 --canonical-symmetries 2)

add_test(NAME eval_corr.DistractorsAreSynthetic
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--seed and --distractors go with --synthetic" $<TARGET_FILE:dpod> eval-corr --model ${CMAKE_SOURCE_DIR}/assets/demo.dpod --dataset ${CMAKE_BINARY_DIR} --distractors 2)

add_test(NAME eval_refiner.CropsNeedDataset
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--crops needs --dataset" $<TARGET_FILE:dpod> eval-refiner --refiner ${CMAKE_SOURCE_DIR}/assets/demo-refiner.dpod --crops 20)

add_test(NAME train.InitRefusesAnotherWidth
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--init: no layer of .*demo.dpod fits this network" $<TARGET_FILE:dpod> train --models ${CMAKE_SOURCE_DIR}/assets/objects --out ${CMAKE_BINARY_DIR}/init_wide.dpod
                 --preset small --width 8 --size 64x48 --batch 1 --steps 1 --init ${CMAKE_SOURCE_DIR}/assets/demo.dpod)

# --init: a refiner's weights do not depend on the crop size (global pooling), so a refiner of another crop
# starts from all of them; one of another width and head size shares none and is refused.
set(TINY_REFINER --models ${CMAKE_SOURCE_DIR}/assets/objects --size 64x48 --width 4 --hidden 4 --batch 1 --steps 1
                 --objects-per-image 1 --points 100)
add_test(NAME train_refiner.InitSource
         COMMAND dpod train-refiner ${TINY_REFINER} --crop 32 --out ${CMAKE_BINARY_DIR}/init_source_refiner.dpod)
set_tests_properties(train_refiner.InitSource PROPERTIES FIXTURES_SETUP init_refiner)
add_test(NAME train_refiner.InitAcrossCropSizes
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh ok "initialised from .*init_source_refiner.dpod: 34 of 34 layers" $<TARGET_FILE:dpod> train-refiner ${TINY_REFINER} --crop 64 --out ${CMAKE_BINARY_DIR}/init_crop64_refiner.dpod
                 --init ${CMAKE_BINARY_DIR}/init_source_refiner.dpod)
add_test(NAME train_refiner.InitRefusesAnotherNetwork
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.sh fail "--init: no layer of .* fits this network" $<TARGET_FILE:dpod> train-refiner ${TINY_REFINER} --crop 32 --width 8 --hidden 8
                 --out ${CMAKE_BINARY_DIR}/init_wide_refiner.dpod --init ${CMAKE_BINARY_DIR}/init_source_refiner.dpod)
set_tests_properties(train_refiner.InitAcrossCropSizes PROPERTIES FIXTURES_REQUIRED init_refiner)
set_tests_properties(train_refiner.InitRefusesAnotherNetwork PROPERTIES FIXTURES_REQUIRED init_refiner)
# dpod train --dataset end to end on a four-image BOP-layout dataset the script builds, and the held-out
# images eval and eval-corr then choose by default.
add_test(NAME train.RealImagesHeldOutEndToEnd
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/held_out_cli.sh $<TARGET_FILE:dpod> ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/held_out_cli)
# dpod refine end to end on a one-image BOP-layout dataset the script builds: rows kept, unknown objects
# and poses behind the camera left as they were (and reported), missing or unreadable images named.
add_test(NAME refine.CsvEndToEnd
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/refine_cli.sh $<TARGET_FILE:dpod>
                 ${CMAKE_BINARY_DIR}/init_source_refiner.dpod ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/refine_cli)
set_tests_properties(refine.CsvEndToEnd PROPERTIES FIXTURES_REQUIRED init_refiner)
# dpod detect end to end with the bundled model on a folder of synthetic images: JSON, overlays, a corrupt
# image skipped (exit status 1) while the others are done, wrong sizes named, --refine.
add_test(NAME detect.FolderEndToEnd
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/detect_cli.sh $<TARGET_FILE:dpod> ${CMAKE_SOURCE_DIR}/assets/demo.dpod
                 ${CMAKE_SOURCE_DIR}/assets/demo-refiner.dpod ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/detect_cli)

# A training run killed with SIGKILL, also while it writes its checkpoint, leaves one that resumes.
add_test(NAME train.KilledRunLeavesACheckpointThatResumes
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/kill_checkpoint.sh $<TARGET_FILE:dpod> ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/kill_checkpoint)
# A lost device (test hook DPOD_FAULT_DEVICE_LOST_AFTER) ends a run with one line; its checkpoint resumes.
add_test(NAME train.LostDeviceEndsWithOneLineAndResumes
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/device_lost.sh $<TARGET_FILE:dpod> ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/device_lost)

# A run paused (SIGSTOP) past the fence-wait limit trains on; work past it ends the run with one line, no crash.
add_test(NAME train.PausedRunTrainsOnAndASlowDeviceEndsWithOneLine
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/device_wait.sh $<TARGET_FILE:dpod> ${CMAKE_SOURCE_DIR}/assets/objects
                 ${CMAKE_BINARY_DIR}/device_wait)

# The dependency rule: no module includes one above it (docs/ARCHITECTURE.md).
add_test(NAME layout.NoUpwardIncludes COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.sh ${CMAKE_SOURCE_DIR})

# The renderer reproduces BOP's ground truth: dpod gt-info on the real LM-O scene (skipped without ../shared).
add_test(NAME gt_info.ReproducesBopsSceneGtInfo
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/gt_info.sh $<TARGET_FILE:dpod> ${DPOD_SHARED_DIR}
                 ${CMAKE_BINARY_DIR}/gt_info)
set_tests_properties(gt_info.ReproducesBopsSceneGtInfo PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)

# The weights policy: the only binaries in git are the shipped models, run checkpoints and fuzz inputs.
add_test(NAME layout.OnlyShippedWeightsAreBinary
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_binaries.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(layout.OnlyShippedWeightsAreBinary PROPERTIES SKIP_RETURN_CODE 77)

# Thin commands: no function in apps/*.cpp over 60 lines (scripts/function_lengths.py lists the longest).
add_test(NAME layout.AppsFunctionsAreShort
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_function_lengths.sh ${CMAKE_SOURCE_DIR} 60)

# The public API as a user gets it: installed (cmake --install) into a fresh prefix, examples/ configured
# against it with find_package(dpod) and built, and examples/detect run on a synthetic image: it prints the
# poses dpod detect gives for the image.
add_test(NAME api.InstalledExampleDetectsLikeTheCommandLine
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_example.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR}
                 ${CMAKE_BINARY_DIR}/install_example "$<$<BOOL:${DPOD_PYTHON}>:${Python3_EXECUTABLE}>")
set_tests_properties(api.InstalledExampleDetectsLikeTheCommandLine PROPERTIES TIMEOUT 600)

# The Python module (python/tests, pytest): one ctest per test function, so ctest's summary counts them.
# render_maps renders through renderer/ directly, for the byte-for-byte comparison with dpod.Renderer.
add_executable(render_maps render_maps.cpp)
target_link_libraries(render_maps PRIVATE dpod_renderer)
set_target_properties(render_maps PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
# dpod detect --video on a video of the demo objects moving along a known trajectory (tests/render_video.cpp
# renders it and scores the runs): per-frame ADD with and without --track, and the overlay video.
add_executable(render_video render_video.cpp)
target_link_libraries(render_video PRIVATE dpod_renderer opencv_videoio)
set_target_properties(render_video PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_test(NAME detect.VideoWithAndWithoutTracking
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/video_track.sh $<TARGET_FILE:dpod> $<TARGET_FILE:render_video>
                 ${CMAKE_SOURCE_DIR}/assets ${CMAKE_BINARY_DIR}/video_track)
set_tests_properties(detect.VideoWithAndWithoutTracking PROPERTIES TIMEOUT 900)
if(DPOD_PYTHON)
  # A sanitized build: python3 is not instrumented, so the ASan runtime must be loaded first, and libstdc++
  # with it (ASan intercepts __cxa_throw only if libstdc++ is there when it starts; without it the first
  # exception the module throws aborts the interpreter).
  set(DPOD_PY_PRELOAD "")
  if(DPOD_SANITIZE)
    execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=libasan.so OUTPUT_VARIABLE DPOD_ASAN_LIB
                    OUTPUT_STRIP_TRAILING_WHITESPACE)
    execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=libstdc++.so OUTPUT_VARIABLE DPOD_STDCXX_LIB
                    OUTPUT_STRIP_TRAILING_WHITESPACE)
    set(DPOD_PY_PRELOAD ";LD_PRELOAD=${DPOD_ASAN_LIB} ${DPOD_STDCXX_LIB}")
  endif()
  file(STRINGS ${CMAKE_SOURCE_DIR}/python/tests/test_dpod.py DPOD_PY_TESTS REGEX "^def test_")
  foreach(LINE ${DPOD_PY_TESTS})
    string(REGEX REPLACE "^def (test_[a-z0-9_]+).*" "\\1" NAME "${LINE}")
    add_test(NAME python.${NAME}
             COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
                     ${CMAKE_SOURCE_DIR}/python/tests/test_dpod.py::${NAME})
    set_tests_properties(python.${NAME} PROPERTIES TIMEOUT 600 ENVIRONMENT
                         "PYTHONPATH=${CMAKE_BINARY_DIR}/python;DPOD_SOURCE_DIR=${CMAKE_SOURCE_DIR};DPOD_BUILD_DIR=${CMAKE_BINARY_DIR}${DPOD_PY_PRELOAD}")
  endforeach()
endif()

# The command-line tests above see the same environment as the GoogleTest ones (appended: some set more).
get_directory_property(DPOD_CLI_TESTS TESTS)
if(DPOD_CLI_TESTS)
  set_property(TEST ${DPOD_CLI_TESTS} APPEND PROPERTY ENVIRONMENT ${DPOD_TEST_ENV})
endif()

# The loaders' fuzz targets, replayed over their committed corpus (tests/fuzz/CMakeLists.txt).
add_subdirectory(fuzz)
