# The command line (cli.cpp, cmd_*.cpp) is a library of its own, gaitflow_cli below: only it
# compiles CLI11. The pipelines' library (what tests, benches and the Python package link) does not.
file(GLOB GAITFLOW_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
file(GLOB GAITFLOW_PIPELINES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM GAITFLOW_PIPELINES_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp ${GAITFLOW_CLI_SOURCES})
add_library(gaitflow_pipelines ${GAITFLOW_PIPELINES_SOURCES})
add_library(gaitflow::pipelines ALIAS gaitflow_pipelines)
target_link_libraries(gaitflow_pipelines PUBLIC gaitflow::nodes
  PRIVATE gaitflow_warnings gaitflow_arch)
target_compile_definitions(gaitflow_pipelines PRIVATE GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
# Only the sweep grid parser is fuzzed here (fuzz/fuzz_grid.cpp): the rest of pipelines/ goes
# without libFuzzer's coverage instrumentation (see GAITFLOW_NO_FUZZ_COVERAGE).
target_compile_options(gaitflow_pipelines PRIVATE ${GAITFLOW_NO_FUZZ_COVERAGE})
set_source_files_properties(sweep_grid.cpp PROPERTIES COMPILE_OPTIONS $<$<BOOL:${GAITFLOW_FUZZ}>:-fsanitize=fuzzer-no-link>)
# GAITFLOW_GLUE_OPTIONS (e.g. -O0 in the CI's sanitizer tree) for the code whose run time the
# tests do not wait on: the command-line glue (cmd_*.cpp, cli.cpp: CLI11's header-only parser) and
# the pipelines' orchestration (plans, store reads and writes, naming, export, reports), where ASan
# + UBSan at -O1 cost twice the compile time of -O0 (stages.cpp 23.5 s against 10.8 s). The maths
# stays at the tree's optimisation: nodes/, identify_units.cpp and identify_scoring.cpp (identification) and
# augment.cpp (synthetic cycles); sweep_grid.cpp keeps its own options (fuzzed, above).
set(GAITFLOW_GLUE_SOURCES ${GAITFLOW_PIPELINES_SOURCES})
list(REMOVE_ITEM GAITFLOW_GLUE_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/identify_units.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/identify_scoring.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/augment.cpp ${CMAKE_CURRENT_SOURCE_DIR}/sweep_grid.cpp)
set_source_files_properties(${GAITFLOW_GLUE_SOURCES} PROPERTIES COMPILE_OPTIONS "${GAITFLOW_GLUE_OPTIONS}")

# The command line, compiled as a unity build in two batches (one per core of a 2-core CI
# machine): CLI11 is header-only, and each cmd_*.cpp parsed and optimised it again (8-14 s each
# with g++ -O2, 120 s of the plain build for 10 files). The files keep their own anonymous
# namespaces apart by not sharing helper names (a unity build fails to compile otherwise), and
# the unity build can be turned off like any other: -DCMAKE_UNITY_BUILD=OFF has no effect here,
# GAITFLOW_CLI_UNITY=OFF does.
option(GAITFLOW_CLI_UNITY "Compile the command line (cli.cpp, cmd_*.cpp) as a unity build" ON)
add_library(gaitflow_cli STATIC ${GAITFLOW_CLI_SOURCES})
target_link_libraries(gaitflow_cli PUBLIC gaitflow::pipelines CLI11::CLI11 PRIVATE gaitflow_warnings gaitflow_arch)
target_compile_definitions(gaitflow_cli PRIVATE GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_compile_options(gaitflow_cli PRIVATE ${GAITFLOW_NO_FUZZ_COVERAGE} ${GAITFLOW_GLUE_OPTIONS})
list(LENGTH GAITFLOW_CLI_SOURCES _gaitflow_cli_n)
math(EXPR _gaitflow_cli_batch "(${_gaitflow_cli_n} + 1) / 2")
set_target_properties(gaitflow_cli PROPERTIES UNITY_BUILD ${GAITFLOW_CLI_UNITY}
  UNITY_BUILD_BATCH_SIZE ${_gaitflow_cli_batch})

add_executable(gaitflow main.cpp)
set_target_properties(gaitflow PROPERTIES GAITFLOW_STATIC_HDF5 ON)  # engine/CMakeLists.txt
target_link_libraries(gaitflow PRIVATE gaitflow_cli gaitflow_warnings)
target_compile_options(gaitflow PRIVATE ${GAITFLOW_GLUE_OPTIONS} ${GAITFLOW_NO_FUZZ_COVERAGE})
