# dpod_runtime: the Vulkan compute runtime (device, buffers, tensors, pipelines, sequences), the layers
# (runtime/ops, one class per shader) and the network graph.
file(GLOB DPOD_RUNTIME_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/ops/*.cpp)
add_library(dpod_runtime STATIC ${DPOD_RUNTIME_SOURCES})
target_include_directories(dpod_runtime PUBLIC ${CMAKE_SOURCE_DIR})
# Entry points are loaded with dlopen (runtime/vulkan_api.cpp): headers only, no link to libvulkan.
target_compile_definitions(dpod_runtime PUBLIC VK_NO_PROTOTYPES)
target_link_libraries(dpod_runtime PUBLIC Vulkan::Headers dpod_shaders nlohmann_json::nlohmann_json
                      Threads::Threads Eigen3::Eigen ${CMAKE_DL_LIBS})
target_link_libraries(dpod_runtime PRIVATE onnx ZLIB::ZLIB)
if(OpenMP_CXX_FOUND)
  target_link_libraries(dpod_runtime PUBLIC OpenMP::OpenMP_CXX)  # Eigen's multithreaded GEMM (CPU baseline)
endif()
