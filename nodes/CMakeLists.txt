# nodes/detail/: kernel internals and parser helpers, compiled in but not installed (their
# headers are not part of the API; see cmake/GaitflowInstall.cmake).
file(GLOB GAITFLOW_NODES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/detail/*.cpp)
add_library(gaitflow_nodes ${GAITFLOW_NODES_SOURCES})
add_library(gaitflow::nodes ALIAS gaitflow_nodes)
target_link_libraries(gaitflow_nodes PUBLIC gaitflow::engine GSL::gsl
  PRIVATE gaitflow_warnings gaitflow_arch)
# Not reached by the fuzz targets (fuzz/: the ASF/AMC, BVH and C3D parsers, text_lines): no
# libFuzzer coverage instrumentation (see GAITFLOW_NO_FUZZ_COVERAGE).
set(GAITFLOW_NODES_UNFUZZED allpairs allpairs_stream median cycle_source dsi dsi_float dsi_pair pca resample model loo_model
  similarity cycles postures gait_events gait_params)
list(TRANSFORM GAITFLOW_NODES_UNFUZZED PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
list(TRANSFORM GAITFLOW_NODES_UNFUZZED APPEND .cpp)
set_source_files_properties(${GAITFLOW_NODES_UNFUZZED} PROPERTIES COMPILE_OPTIONS "${GAITFLOW_NO_FUZZ_COVERAGE}")
# UBSan's pointer-overflow check (pointer arithmetic that wraps around the address space) off for the
# DSI kernels only, in the sanitizer trees: on their unrolled, vectorised row loops it was most of
# the compile time (clang 14, ASan + UBSan at -O1: dsi.cpp 73 s with it, 30 s without; the pair
# kernel dsi_pair.cpp, which had neither exemption, was the slowest file of the CI's sanitizer
# tree), and every access those pointers make is still bounds-checked by ASan; every other UBSan
# check stays.
# The pair kernels' compile-time-b variants likewise: in the sanitizer trees only the run-time b
# and b = 10 are instantiated (GAITFLOW_FEW_KERNEL_VARIANTS: dsi_pair.cpp took 282 s of a 494 s
# sanitizer build with its 17, 20 s with two). The run-time-b kernel is the same template code,
# so ASan still checks every access of it on every b the tests use; the Release suite checks
# each compile-time variant bitwise against the reference.
if(GAITFLOW_SANITIZE OR GAITFLOW_FUZZ)
  set_property(SOURCE dsi.cpp dsi_float.cpp dsi_pair.cpp APPEND PROPERTY COMPILE_OPTIONS -fno-sanitize=pointer-overflow)
  set_property(SOURCE dsi_float.cpp dsi_pair.cpp APPEND PROPERTY COMPILE_DEFINITIONS GAITFLOW_FEW_KERNEL_VARIANTS)
endif()
