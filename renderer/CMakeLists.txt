# dpod_renderer: models, correspondence textures and the headless Vulkan renderer.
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
