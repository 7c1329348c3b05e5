# libdpod: the public C++ API (api/include/dpod/dpod.h) as one shared library, installed with a CMake package
# (find_package(dpod) gives dpod::dpod). The layers under it are linked in whole and their symbols hidden
# (--exclude-libs), so a program sees only the header's names and brings its own OpenCV or Eigen freely.
add_library(dpod_lib SHARED detector_api.cpp renderer_api.cpp)
target_include_directories(dpod_lib PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                           $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(dpod_lib PRIVATE dpod_pipeline dpod_renderer dpod_pose dpod_runtime)
target_link_options(dpod_lib PRIVATE -Wl,--exclude-libs,ALL)
target_compile_definitions(dpod_lib PRIVATE DPOD_VERSION="${PROJECT_VERSION}")
set_target_properties(dpod_lib PROPERTIES OUTPUT_NAME dpod EXPORT_NAME dpod VERSION ${PROJECT_VERSION}
                                          SOVERSION ${PROJECT_VERSION_MAJOR}
                                          LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
add_library(dpod::dpod ALIAS dpod_lib)

include(CMakePackageConfigHelpers)
install(TARGETS dpod_lib EXPORT dpodTargets LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(FILES include/dpod/dpod.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dpod)
install(EXPORT dpodTargets NAMESPACE dpod:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dpod)
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/dpodConfig.cmake.in
                              ${CMAKE_CURRENT_BINARY_DIR}/dpodConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dpod)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/dpodConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/dpodConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/dpodConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/dpod)
