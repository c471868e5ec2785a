find_package(Catch2 REQUIRED)
include(Catch)
add_library(gaitflow_catch_main OBJECT main.cpp)
target_link_libraries(gaitflow_catch_main PUBLIC Catch2::Catch2)
# Catch2's whole implementation is compiled here (CATCH_CONFIG_MAIN): harness code, like the tests.
target_compile_options(gaitflow_catch_main PRIVATE ${GAITFLOW_GLUE_OPTIONS}
  $<$<BOOL:${GAITFLOW_FUZZ}>:-fno-sanitize=fuzzer-no-link>)

# One test executable per tests/test_*.cpp, all registered with ctest.
file(GLOB GAITFLOW_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
if(NOT GAITFLOW_WITH_MPI)  # the mpirun tests exist only in MPI builds (scripts/setup.sh makes one)
  list(REMOVE_ITEM GAITFLOW_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/test_mpi.cpp)
endif()
# One precompiled header for every test executable (they all have the same compile flags): the
# system headers each test used to parse on its own (Catch2, Eigen, oneTBB's flow graph, HDF5,
# the standard library). The first test builds it, the others reuse it (REUSE_FROM), so it is
# compiled once per tree. GAITFLOW_TEST_PCH=OFF compiles each test without it.
option(GAITFLOW_TEST_PCH "Precompiled header for the test executables" ON)
set(GAITFLOW_TEST_PCH_HEADERS <catch2/catch.hpp> <Eigen/Core> <oneapi/tbb/flow_graph.h> <hdf5.h>
  <algorithm> <cmath> <cstdint> <filesystem> <fstream> <map> <random> <set> <sstream> <string>
  <thread> <vector>)
list(GET GAITFLOW_TEST_SOURCES 0 GAITFLOW_TEST_PCH_OWNER)
get_filename_component(GAITFLOW_TEST_PCH_OWNER ${GAITFLOW_TEST_PCH_OWNER} NAME_WE)
foreach(src ${GAITFLOW_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} tests_common.hpp synthetic_store.hpp figure_tests.hpp)
  if(GAITFLOW_TEST_PCH AND name STREQUAL GAITFLOW_TEST_PCH_OWNER)
    target_precompile_headers(${name} PRIVATE ${GAITFLOW_TEST_PCH_HEADERS})
  elseif(GAITFLOW_TEST_PCH)
    target_precompile_headers(${name} REUSE_FROM ${GAITFLOW_TEST_PCH_OWNER})
  endif()
  if(GAITFLOW_FUZZ)  # libFuzzer's coverage instrumentation is for the fuzz targets' code only
    target_compile_options(${name} PRIVATE -fno-sanitize=fuzzer-no-link)
  endif()
  target_link_libraries(${name} PRIVATE gaitflow::pipelines gaitflow_catch_main gaitflow_arch
    ${HDF5_C_LIBRARIES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    GAITFLOW_BINARY="$<TARGET_FILE:gaitflow>"
    GAITFLOW_TEST_CACHE_DIR="${CMAKE_BINARY_DIR}/test-cache"
    $<$<BOOL:${GAITFLOW_WITH_MPI}>:GAITFLOW_MPIEXEC="${MPIEXEC_EXECUTABLE}">)
  add_dependencies(${name} gaitflow)
  # --warn NoTests: a registered name that matches no test case fails instead of passing empty
  # (a `;` in a TEST_CASE name once split it into two names that ran nothing).
  catch_discover_tests(${name} WORKING_DIRECTORY ${CMAKE_BINARY_DIR} TEST_PREFIX "${name}:"
    EXTRA_ARGS --warn NoTests)
endforeach()

# The tidy CSV export read with pandas (Debian's /usr/bin/python3 and python3-pandas, python3-h5py).
if(EXISTS /usr/bin/python3)
  add_test(NAME outputs_pandas COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/outputs_pandas.py
    $<TARGET_FILE:gaitflow> ${CMAKE_SOURCE_DIR})
  set_tests_properties(outputs_pandas PROPERTIES SKIP_RETURN_CODE 77 LABELS "python;real")
endif()

# scripts/openset_stats.py (issue 17 item 2) on `openset --queries-csv`: its raw EER is the stored one,
# its nested statistics leave every query's trial or subject out.
if(EXISTS /usr/bin/python3)
  add_test(NAME openset_stats COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/openset_stats_check.py
    $<TARGET_FILE:gaitflow> ${CMAKE_SOURCE_DIR})
  set_tests_properties(openset_stats PROPERTIES SKIP_RETURN_CODE 77 LABELS "python;real")
endif()

# The docs' benchmark tables are the ones scripts/bench_tables.py makes from bench/results/*.json
# (issue 20: tables made by a script, not by hand): fails when a table was edited by hand or a
# JSON file changed without regenerating them.
if(EXISTS /usr/bin/python3)
  add_test(NAME bench_tables_current COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/scripts/bench_tables.py --check
    ${CMAKE_SOURCE_DIR}/docs/performance.md ${CMAKE_SOURCE_DIR}/README.md)
endif()
