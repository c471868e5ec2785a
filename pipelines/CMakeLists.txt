file(GLOB GAITFLOW_PIPELINES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM GAITFLOW_PIPELINES_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
add_library(gaitflow_pipelines ${GAITFLOW_PIPELINES_SOURCES})
add_library(gaitflow::pipelines ALIAS gaitflow_pipelines)
target_link_libraries(gaitflow_pipelines PUBLIC gaitflow::nodes CLI11::CLI11
  PRIVATE gaitflow_warnings gaitflow_arch)
target_compile_definitions(gaitflow_pipelines PRIVATE GAITFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_compile_options(gaitflow_pipelines PRIVATE ${GAITFLOW_GLUE_OPTIONS})

add_executable(gaitflow main.cpp)
target_link_libraries(gaitflow PRIVATE gaitflow::pipelines gaitflow_warnings)
target_compile_options(gaitflow PRIVATE ${GAITFLOW_GLUE_OPTIONS})
