# The Python module (import dpod) over the public C++ API, built into build/python. pybind11, NumPy and pytest
# come from Debian (pybind11-dev, python3-numpy, python3-pytest), which installs them for Debian's own
# interpreter: where another python3 comes first on PATH (pyenv), /usr/bin/python3 is chosen unless
# -DPython3_EXECUTABLE says otherwise. -DDPOD_PYTHON=OFF builds without it.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The interpreter the dpod module is built for")
endif()
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG REQUIRED)
pybind11_add_module(dpod_python dpod_python.cpp)
target_link_libraries(dpod_python PRIVATE dpod_lib)
set_target_properties(dpod_python PROPERTIES OUTPUT_NAME dpod LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
# cmake --install puts the module beside the library: PREFIX/lib/python3/dist-packages (Debian's layout for
# modules of every Python 3), finding libdpod one folder up through its RPATH.
set_target_properties(dpod_python PROPERTIES INSTALL_RPATH "$ORIGIN/../..")
install(TARGETS dpod_python LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/python3/dist-packages)
