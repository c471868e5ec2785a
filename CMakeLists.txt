cmake_minimum_required(VERSION 3.25)
project(gaitflow VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(GAITFLOW_BUILD_TESTS "Build the test suite" ON)
option(GAITFLOW_BUILD_BENCH "Build the benchmarks in bench/" OFF)
option(GAITFLOW_NATIVE "Compile for the build machine's CPU (-march=native)" ON)
option(GAITFLOW_SANITIZE "Build everything with ASan + UBSan (any undefined behaviour aborts)" OFF)
option(GAITFLOW_FUZZ "Build the libFuzzer targets in fuzz/ (clang only: CC=clang CXX=clang++)" OFF)
# The Python package (python/, docs/python.md): ON when Debian's python3 with its headers and
# pybind11 are found; never in the sanitizer and fuzz trees (an instrumented extension module
# cannot be loaded into an uninstrumented interpreter).
option(GAITFLOW_PYTHON "Build the Python package gaitflow (pybind11, Debian's /usr/bin/python3)" ON)
option(GAITFLOW_STATIC_HDF5 "Link the gaitflow binary with HDF5's static library where there is one (a faster process start: engine/CMakeLists.txt)" ON)
option(GAITFLOW_WITH_MPI "Run sync and sweep over MPI ranks (mpirun -np K gaitflow ...; Debian libopenmpi-dev)" OFF)

# Sanitizers (issue 9): GAITFLOW_SANITIZE for the test suite (gcc or clang), GAITFLOW_FUZZ for
# the fuzz targets (clang: coverage instrumentation for libFuzzer on every target, the fuzzer
# main linked into fuzz/ executables only). -fno-sanitize-recover: UB fails, not just warns.
if(GAITFLOW_SANITIZE OR GAITFLOW_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(GAITFLOW_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "GAITFLOW_FUZZ=ON needs clang with libFuzzer: configure with CC=clang CXX=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
  # Line tables (file:line and inlined frames in sanitizer and libFuzzer reports) unless the
  # build type's flags already choose the debug info (.ci/run's tree: -g1). Full -g here, after
  # those flags, overrode them and made the sanitizer tree's compile and link slower.
  string(TOUPPER "${CMAKE_BUILD_TYPE}" _gaitflow_bt)
  if(NOT " ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_gaitflow_bt}} " MATCHES " -g")
    add_compile_options(-g1)
  endif()
endif()

# libFuzzer's coverage instrumentation (counters and comparison tracing at every branch) is for
# the code the fuzz targets reach: engine/ (the store reader), the parsers in nodes/ and the sweep
# grid parser. The kernels, the maths and the pipelines' stages are not fuzzed; without it they
# compile and run faster in the CI's sanitizer tree, under the same ASan + UBSan checks.
set(GAITFLOW_NO_FUZZ_COVERAGE $<$<BOOL:${GAITFLOW_FUZZ}>:-fno-sanitize=fuzzer-no-link>)

# Extra compile options for the code whose run time does not matter to the tests (the command-line
# glue in pipelines/, the test and fuzz executables' own code), after the build type's flags.
# scripts/ci_hardening.sh sets -O0 for its sanitizer tree: ASan + UBSan at -O1 made that code
# (CLI11's header-only parser instantiated in each command's file) most of the tree's compile
# time; engine/ and nodes/, where the tests spend their time, keep the build type's -O1.
set(GAITFLOW_GLUE_OPTIONS "" CACHE STRING "Extra compile options for the CLI glue and the pipelines' orchestration (pipelines/ but identify_units.cpp and augment.cpp), Catch2's main and fuzz/ (e.g. -O0)")

find_package(TBB REQUIRED COMPONENTS tbb)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(ZLIB REQUIRED)  # the store deflates its chunks itself, in parallel (engine/store_chunks.cpp)
find_package(CLI11 REQUIRED)
find_package(GSL REQUIRED)
if(GAITFLOW_WITH_MPI)
  find_package(MPI REQUIRED COMPONENTS C)
endif()

# Warnings for our own targets only (users of the library do not inherit them).
add_library(gaitflow_warnings INTERFACE)
target_compile_options(gaitflow_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
  -Wno-sign-conversion
  # g++ 12 false positives inside Eigen's AVX-512 intrinsics (avx512fintrin.h)
  $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
add_library(gaitflow_arch INTERFACE)
# Eigen's object layout (the alignment of its fixed-size types and of its heap blocks) follows the
# SIMD flags unless pinned. Pinned to AVX-512's 64 bytes here (what -march=native gives on an
# AVX-512 machine anyway), it is the same for every caller, so a project using the installed
# package may compile with any flags. -march=native itself is for gaitflow's own targets only
# ($<BUILD_INTERFACE>: not exported, never forced on consumers).
target_compile_definitions(gaitflow_arch INTERFACE EIGEN_MAX_ALIGN_BYTES=64 EIGEN_MAX_STATIC_ALIGN_BYTES=64)
if(GAITFLOW_NATIVE)
  target_compile_options(gaitflow_arch INTERFACE $<BUILD_INTERFACE:-march=native>)
endif()
if(GAITFLOW_SANITIZE OR GAITFLOW_FUZZ)
  # Whatever links the instrumented libraries (an installed package's users too) needs the runtime.
  target_link_options(gaitflow_arch INTERFACE -fsanitize=address,undefined)
endif()

# Version and git sha for the store's `producer` attribute.
execute_process(COMMAND git rev-parse --short=12 HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE GAITFLOW_GIT_SHA OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT GAITFLOW_GIT_SHA)
  set(GAITFLOW_GIT_SHA "unknown")
endif()

add_subdirectory(engine)
add_subdirectory(nodes)
add_subdirectory(pipelines)
include(cmake/GaitflowInstall.cmake)  # cmake --install: headers, libraries, find_package(gaitflow)

if(GAITFLOW_FUZZ)
  add_subdirectory(fuzz)
endif()

if(GAITFLOW_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
# After enable_testing(): python/ registers the test_python:* tests.
if(GAITFLOW_PYTHON AND NOT GAITFLOW_SANITIZE AND NOT GAITFLOW_FUZZ)
  add_subdirectory(python)
endif()
if(GAITFLOW_BUILD_BENCH)
  add_subdirectory(bench)
endif()
