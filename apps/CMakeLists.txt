# The dpod executable: main.cpp plus every apps/cmd_*.cpp, each registering its own subcommand.
file(GLOB DPOD_COMMAND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
# The registry and argument parser (CLI11) on their own, so the apps tests link them.
find_package(CLI11 REQUIRED)
add_library(dpod_cli STATIC cli.cpp)
target_include_directories(dpod_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dpod_cli PUBLIC CLI11::CLI11)
add_executable(dpod main.cpp ${DPOD_COMMAND_SOURCES} detect_video.cpp)
# videoio (dpod detect --video) only here: the libraries read images, never videos.
target_link_libraries(dpod PRIVATE dpod_cli dpod_pipeline dpod_renderer dpod_pose dpod_runtime opencv_videoio)
set_target_properties(dpod PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(dpod PRIVATE DPOD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
install(TARGETS dpod RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
