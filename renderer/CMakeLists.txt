# dpod_renderer: meshes (PLY, glTF, the procedural demo objects), correspondence models, the headless Vulkan
# rasterizer and BOP ground-truth info. Depends on dpod_runtime and dpod_pose only.
file(GLOB DPOD_RENDERER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(NOT DPOD_RENDERER_SOURCES)
  # Until the renderer has sources: an empty library so the rest links.
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/empty.cpp "")
  set(DPOD_RENDERER_SOURCES ${CMAKE_CURRENT_BINARY_DIR}/empty.cpp)
endif()
add_library(dpod_renderer STATIC ${DPOD_RENDERER_SOURCES})
target_include_directories(dpod_renderer PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(dpod_renderer PUBLIC dpod_runtime dpod_pose ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(dpod_renderer SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
# tinygltf (header only, Debian: /usr/include/tiny_gltf.h) includes <stb_image.h> and <stb_image_write.h>,
# which libstb-dev installs under /usr/include/stb; it parses JSON with nlohmann_json (linked above).
find_path(DPOD_TINYGLTF_INCLUDE tiny_gltf.h REQUIRED)
find_path(DPOD_STB_INCLUDE stb_image.h PATH_SUFFIXES stb REQUIRED)
target_include_directories(dpod_renderer SYSTEM PRIVATE ${DPOD_TINYGLTF_INCLUDE} ${DPOD_STB_INCLUDE})
# The procedural demo objects are committed (assets/objects) and must be rebuilt bit for bit on any machine:
# no fused multiply-add contraction there, which -march=native would otherwise turn on where the CPU has FMA.
set_source_files_properties(procedural_objects.cpp procedural_surface.cpp
  PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# Every file that includes tiny_gltf.h must agree: textures are decoded with OpenCV (gltf_reader.cpp's
# decode_image), never with the stb_image tinygltf bundles (fuzzing found a heap overflow in it).
target_compile_definitions(dpod_renderer PRIVATE TINYGLTF_NO_STB_IMAGE)
