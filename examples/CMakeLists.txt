# The example programs, built against an installed dpod (find_package(dpod)), as a user's project would be.
cmake_minimum_required(VERSION 3.22)
project(dpod_examples LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(dpod REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_executable(detect detect.cpp)
target_link_libraries(detect PRIVATE dpod::dpod ${OpenCV_LIBS})
target_include_directories(detect SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
