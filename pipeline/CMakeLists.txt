# dpod_pipeline: the DPOD method on top of the generic layers: its networks (the correspondence network, on
# its own encoder or an imported one, and the refiner), the detector and refiner in use, their training data
# (synthetic renders, BOP images) and trainers, and their evaluation. Depends on dpod_renderer, dpod_pose and
# dpod_runtime; nothing below includes it (docs/ARCHITECTURE.md, tests/check_layers.sh).
file(GLOB DPOD_PIPELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(dpod_pipeline STATIC ${DPOD_PIPELINE_SOURCES})
target_include_directories(dpod_pipeline PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(dpod_pipeline PUBLIC dpod_renderer dpod_pose dpod_runtime ${OpenCV_LIBS}
                      nlohmann_json::nlohmann_json)
target_include_directories(dpod_pipeline SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
