find_package(Catch2 REQUIRED)
include(Catch)
add_library(gaitflow_catch_main OBJECT main.cpp)
target_link_libraries(gaitflow_catch_main PUBLIC Catch2::Catch2)

# One test executable per tests/test_*.cpp, all registered with ctest.
file(GLOB GAITFLOW_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
if(NOT GAITFLOW_WITH_MPI)  # the mpirun tests exist only in MPI builds (scripts/setup.sh makes one)
  list(REMOVE_ITEM GAITFLOW_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/test_mpi.cpp)
endif()
foreach(src ${GAITFLOW_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} tests_common.hpp synthetic_store.hpp figure_tests.hpp)
  target_link_libraries(${name} PRIVATE gaitflow::pipelines gaitflow_catch_main gaitflow_arch
    ${HDF5_C_LIBRARIES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    GAITFLOW_BINARY="$<TARGET_FILE:gaitflow>"
    $<$<BOOL:${GAITFLOW_WITH_MPI}>:GAITFLOW_MPIEXEC="${MPIEXEC_EXECUTABLE}">)
  add_dependencies(${name} gaitflow)
  catch_discover_tests(${name} WORKING_DIRECTORY ${CMAKE_BINARY_DIR} TEST_PREFIX "${name}:")
endforeach()
