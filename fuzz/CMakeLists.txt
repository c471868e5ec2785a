# libFuzzer targets (GAITFLOW_FUZZ=ON, clang only; see scripts/fuzz.sh). The whole project is
# compiled with -fsanitize=fuzzer-no-link,address,undefined by the top-level CMakeLists.txt;
# only these executables link the libFuzzer main.
function(gaitflow_fuzz_target name src)
  add_executable(${name} ${src} fuzz_common.hpp seed_store.hpp)
  target_link_libraries(${name} PRIVATE gaitflow::pipelines gaitflow_arch)
  target_compile_definitions(${name} PRIVATE GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}" ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_compile_options(${name} PRIVATE ${GAITFLOW_GLUE_OPTIONS})
endfunction()

gaitflow_fuzz_target(fuzz_amc fuzz_amc.cpp)
gaitflow_fuzz_target(fuzz_asf fuzz_amc.cpp GAITFLOW_FUZZ_ASF_MODE)
gaitflow_fuzz_target(fuzz_bvh fuzz_bvh.cpp)
gaitflow_fuzz_target(fuzz_c3d fuzz_c3d.cpp)
gaitflow_fuzz_target(fuzz_store fuzz_store.cpp)
gaitflow_fuzz_target(fuzz_grid fuzz_grid.cpp)
add_custom_target(fuzz_all DEPENDS fuzz_amc fuzz_asf fuzz_bvh fuzz_c3d fuzz_store fuzz_grid)
