# nodes/detail/: kernel internals and parser helpers, compiled in but not installed (their
# headers are not part of the API; see cmake/GaitflowInstall.cmake).
file(GLOB GAITFLOW_NODES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/detail/*.cpp)
add_library(gaitflow_nodes ${GAITFLOW_NODES_SOURCES})
add_library(gaitflow::nodes ALIAS gaitflow_nodes)
target_link_libraries(gaitflow_nodes PUBLIC gaitflow::engine GSL::gsl
  PRIVATE gaitflow_warnings gaitflow_arch)
