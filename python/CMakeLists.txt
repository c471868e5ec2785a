# The Python package `gaitflow` (docs/python.md): the compiled module gaitflow._core (pybind11) over
# the same engine libraries as the CLI, and the pure-Python layer in python/gaitflow/.
#
# The build lays the whole package out in BUILD/python/gaitflow/ (the .py files and _core*.so), so
# `PYTHONPATH=BUILD/python` (or the gaitflow.pth that scripts/setup.sh puts into Debian python's
# user site directory) makes `import gaitflow` work; `cmake --install` installs it into the
# prefix's Debian dist-packages (e.g. /usr/local/lib/python3/dist-packages).
#
# Debian's interpreter is found explicitly (Python3_EXECUTABLE=/usr/bin/python3), never whatever
# python3 comes first on PATH: its numpy, pandas and pybind11 are the Debian packages.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python the package is built for (Debian's)")
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module QUIET)
if(Python3_FOUND)
  execute_process(COMMAND ${Python3_EXECUTABLE} -c "import pybind11; print(pybind11.get_cmake_dir())"
    OUTPUT_VARIABLE _gaitflow_pybind11_dir OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  find_package(pybind11 2.10 CONFIG QUIET HINTS ${_gaitflow_pybind11_dir} /usr/lib/cmake/pybind11)
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "gaitflow: Python package not built (needs Debian's python3-dev and pybind11-dev; scripts/setup.sh installs them)")
  set(GAITFLOW_PYTHON_BUILT OFF PARENT_SCOPE)
  return()
endif()
set(GAITFLOW_PYTHON_BUILT ON PARENT_SCOPE)
message(STATUS "gaitflow: Python package for ${Python3_EXECUTABLE} (${Python3_VERSION}), pybind11 ${pybind11_VERSION}")

set(GAITFLOW_PY_DIR ${CMAKE_BINARY_DIR}/python/gaitflow)
# No link-time optimisation (pybind11_add_module's default in Release builds when this is unset):
# the module is thin glue over the engine's already-optimised static libraries, and LTO's serial
# LTRANS jobs only lengthened the build.
set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
pybind11_add_module(gaitflow_python MODULE bindings.cpp bindings_store.cpp bindings.hpp)
set_target_properties(gaitflow_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${GAITFLOW_PY_DIR})
target_link_libraries(gaitflow_python PRIVATE gaitflow::pipelines gaitflow_arch)

# The pure-Python files, copied beside the module (re-copied when they change).
file(GLOB GAITFLOW_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gaitflow/*.py)
foreach(f ${GAITFLOW_PY_SOURCES})
  get_filename_component(name ${f} NAME)
  configure_file(${f} ${GAITFLOW_PY_DIR}/${name} COPYONLY)
endforeach()

# cmake --install: the package into <prefix>/lib/python3/dist-packages (Debian's layout for
# site-wide packages: on its sys.path for /usr/local and /usr prefixes). GAITFLOW_PYTHON_INSTALL_DIR
# chooses another place.
set(GAITFLOW_PYTHON_INSTALL_DIR lib/python3/dist-packages CACHE STRING
  "Where cmake --install puts the gaitflow Python package (relative to the prefix, or absolute)")
install(TARGETS gaitflow_python LIBRARY DESTINATION ${GAITFLOW_PYTHON_INSTALL_DIR}/gaitflow)
install(FILES ${GAITFLOW_PY_SOURCES} DESTINATION ${GAITFLOW_PYTHON_INSTALL_DIR}/gaitflow)

if(GAITFLOW_BUILD_TESTS)
  # tests/python/test_*.py, one ctest test each: test_python:<name> (and test_python:example).
  file(GLOB GAITFLOW_PY_TESTS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/python/test_*.py)
  set(_env "PYTHONPATH=${CMAKE_BINARY_DIR}/python" "GAITFLOW_BINARY=$<TARGET_FILE:gaitflow>"
           "GAITFLOW_SOURCE_DIR=${PROJECT_SOURCE_DIR}" "PYTHONDONTWRITEBYTECODE=1")
  foreach(t ${GAITFLOW_PY_TESTS})
    get_filename_component(name ${t} NAME_WE)
    string(REGEX REPLACE "^test_" "" short ${name})
    add_test(NAME test_python:${short}
      COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${t}
      WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
    set_tests_properties(test_python:${short} PROPERTIES ENVIRONMENT "${_env}")
  endforeach()
  add_test(NAME test_python:example
    COMMAND ${CMAKE_COMMAND} -E env ${_env}
      ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tests/python/run_example.py ${PROJECT_SOURCE_DIR}/examples/fig2_confusion.py)
endif()
