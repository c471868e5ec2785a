# `cmake --install`: headers, static libraries, the gaitflow binary, its scripts and a CMake package
# (find_package(gaitflow) -> gaitflow::engine, gaitflow::nodes, gaitflow::pipelines).
# Included from the top-level CMakeLists.txt after the targets exist.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(GAITFLOW_INSTALL_INCLUDEDIR ${CMAKE_INSTALL_INCLUDEDIR}/gaitflow)
set(GAITFLOW_INSTALL_DATADIR ${CMAKE_INSTALL_DATADIR}/gaitflow)
set(GAITFLOW_INSTALL_CMAKEDIR ${CMAKE_INSTALL_LIBDIR}/cmake/gaitflow)
# Only recorded in gaitflowConfig.cmake (gaitflow_ARCH_FLAGS), for information: the exported
# gaitflow::arch carries the Eigen alignment defines, not these flags (see CMakeLists.txt).
if(GAITFLOW_NATIVE)
  set(GAITFLOW_ARCH_FLAGS "-march=native")
else()
  set(GAITFLOW_ARCH_FLAGS "")
endif()

# Installed names: gaitflow::engine etc. (the same as the in-tree ALIAS targets).
set_target_properties(gaitflow_engine PROPERTIES EXPORT_NAME engine)
set_target_properties(gaitflow_nodes PROPERTIES EXPORT_NAME nodes)
set_target_properties(gaitflow_pipelines PROPERTIES EXPORT_NAME pipelines)
set_target_properties(gaitflow_arch PROPERTIES EXPORT_NAME arch)
# Only a $<LINK_ONLY:> dependency of the static libraries (its warning flags never reach users),
# but every target in their link interface must be exported.
set_target_properties(gaitflow_warnings PROPERTIES EXPORT_NAME warnings)

# Consumers find the headers under <prefix>/include/gaitflow: "engine/store.hpp", "gaitflow/version.hpp".
target_include_directories(gaitflow_engine PUBLIC $<INSTALL_INTERFACE:${GAITFLOW_INSTALL_INCLUDEDIR}>)

install(TARGETS gaitflow_engine gaitflow_nodes gaitflow_pipelines gaitflow_arch gaitflow_warnings
  EXPORT gaitflowTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# The binary is copied as built: its RUNPATH entries are system directories (HDF5's where it links
# the shared library, Open MPI's), which CMake's RPATH rewriting trips over (it expects the "dir:"
# it passed to the linker).
install(PROGRAMS $<TARGET_FILE:gaitflow> DESTINATION ${CMAKE_INSTALL_BINDIR})

# Every header but those under a detail/ folder (kernel internals, parser helpers: not API).
foreach(dir engine nodes pipelines)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/${dir}/ DESTINATION ${GAITFLOW_INSTALL_INCLUDEDIR}/${dir}
    FILES_MATCHING PATTERN "*.hpp" PATTERN "detail" EXCLUDE)
endforeach()
install(FILES ${PROJECT_BINARY_DIR}/engine/generated/gaitflow/version.hpp
  DESTINATION ${GAITFLOW_INSTALL_INCLUDEDIR}/gaitflow)
# `gaitflow plot`/`report` look for their scripts beside the binary too (share/gaitflow/scripts).
install(FILES ${PROJECT_SOURCE_DIR}/scripts/plot.py ${PROJECT_SOURCE_DIR}/scripts/report.py
  DESTINATION ${GAITFLOW_INSTALL_DATADIR}/scripts
  PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
install(FILES ${PROJECT_SOURCE_DIR}/docs/store.md DESTINATION ${CMAKE_INSTALL_DOCDIR} OPTIONAL)

install(EXPORT gaitflowTargets NAMESPACE gaitflow:: DESTINATION ${GAITFLOW_INSTALL_CMAKEDIR})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/gaitflowConfig.cmake.in
  ${PROJECT_BINARY_DIR}/gaitflowConfig.cmake
  INSTALL_DESTINATION ${GAITFLOW_INSTALL_CMAKEDIR}
  PATH_VARS GAITFLOW_INSTALL_INCLUDEDIR GAITFLOW_INSTALL_DATADIR)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/gaitflowConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/gaitflowConfig.cmake ${PROJECT_BINARY_DIR}/gaitflowConfigVersion.cmake
  DESTINATION ${GAITFLOW_INSTALL_CMAKEDIR})
