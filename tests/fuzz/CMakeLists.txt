# The loaders' fuzz targets (fuzz_*.cpp, one loader each). Two builds of the same sources:
#  - always: replay_NAME, a plain program that feeds every file of corpus/NAME/ to the target once; ctest
#    runs it, so inputs that once crashed a loader stay regression tests without clang;
#  - with -DDPOD_FUZZ=ON (clang, scripts/fuzz.sh): fuzz_NAME, the libFuzzer binary.
file(GLOB DPOD_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(SRC ${DPOD_FUZZ_SOURCES})
  get_filename_component(TARGET_NAME ${SRC} NAME_WE)
  string(REGEX REPLACE "^fuzz_" "" LOADER ${TARGET_NAME})
  if(DPOD_FUZZ)
    add_executable(${TARGET_NAME} ${SRC})
    target_link_options(${TARGET_NAME} PRIVATE -fsanitize=fuzzer)
  else()
    set(TARGET_NAME replay_${LOADER})
    add_executable(${TARGET_NAME} ${SRC} ${CMAKE_CURRENT_SOURCE_DIR}/replay_main.cpp)
    add_test(NAME fuzz.${LOADER}.CorpusReplays COMMAND ${TARGET_NAME} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${LOADER})
  endif()
  target_include_directories(${TARGET_NAME} PRIVATE ${CMAKE_SOURCE_DIR})
  # Each links only its loader's library, so that fuzzing the BOP files does not build the renderer.
  if(LOADER MATCHES "^(ply|gltf)$")
    target_link_libraries(${TARGET_NAME} PRIVATE dpod_renderer)
  elseif(LOADER MATCHES "^(network|onnx)$")
    target_link_libraries(${TARGET_NAME} PRIVATE dpod_runtime)
  else()
    target_link_libraries(${TARGET_NAME} PRIVATE dpod_pose)
  endif()
endforeach()
