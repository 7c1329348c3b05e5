# dpod_pose: CPU pose block (decoding, RANSAC-PnP, metrics, BOP IO). Owned by the pose work.
file(GLOB DPOD_POSE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(dpod_pose STATIC ${DPOD_POSE_SOURCES})
target_include_directories(dpod_pose PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(dpod_pose PUBLIC Eigen3::Eigen ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(dpod_pose SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
