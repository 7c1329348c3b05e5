# The dpod executable: main.cpp plus every apps/cmd_*.cpp, each registering its own subcommand.
file(GLOB DPOD_COMMAND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(dpod main.cpp ${DPOD_COMMAND_SOURCES})
target_link_libraries(dpod PRIVATE dpod_pipeline dpod_renderer dpod_pose dpod_runtime)
set_target_properties(dpod PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(dpod PRIVATE DPOD_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
