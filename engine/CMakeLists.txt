configure_file(version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/gaitflow/version.hpp @ONLY)
# Every engine/*.cpp. The store is several files by job: store.cpp (reading), store_writer.cpp
# (a writer's lifetime and commit), store_write.cpp (what it writes), store_files.cpp (lock, temp
# files, links), store_provenance.cpp (ingest ids, ReadScope), store_hdf5.cpp (the HDF5 helpers);
# their shared private declarations are in detail/store_internal.hpp (not installed).
file(GLOB GAITFLOW_ENGINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(gaitflow_engine ${GAITFLOW_ENGINE_SOURCES})
add_library(gaitflow::engine ALIAS gaitflow_engine)
target_include_directories(gaitflow_engine PUBLIC
  $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/generated>)
target_include_directories(gaitflow_engine SYSTEM PUBLIC ${HDF5_C_INCLUDE_DIRS})
# gaitflow_arch is PUBLIC: it pins Eigen's alignment (EIGEN_MAX_*ALIGN_BYTES), so everything that
# shares Eigen types with the engine has the same layout; its -march=native is build-tree only.
# HDF5: the shared library, or for an executable with the target property GAITFLOW_STATIC_HDF5
# (the gaitflow binary, see GAITFLOW_STATIC_HDF5 below) the static one. Debian's libhdf5.so
# needs libcurl (its S3 driver) and with it about 30 more shared libraries (TLS, Kerberos, LDAP,
# SSH): loading and relocating them was 9-10 of the 23 CPU-ms of `gaitflow --version` and of the
# serial start of every command on the development VM; the static archive pulls in only the
# drivers the store uses (libz, libsz). Tests, benches and the Python module link the shared one.
add_library(gaitflow_hdf5_shared INTERFACE)
target_link_libraries(gaitflow_hdf5_shared INTERFACE ${HDF5_C_LIBRARIES})
add_library(gaitflow_hdf5_static INTERFACE)
get_filename_component(_gaitflow_hdf5_dir "${HDF5_C_LIBRARY_hdf5}" DIRECTORY)
find_library(GAITFLOW_HDF5_STATIC_LIBRARY NAMES libhdf5.a libhdf5_serial.a HINTS ${_gaitflow_hdf5_dir} NO_DEFAULT_PATH)
find_library(GAITFLOW_SZ_LIBRARY NAMES sz)
get_target_property(_gaitflow_engine_type gaitflow_engine TYPE)
if(GAITFLOW_STATIC_HDF5 AND GAITFLOW_HDF5_STATIC_LIBRARY AND _gaitflow_engine_type STREQUAL "STATIC_LIBRARY")
  target_link_libraries(gaitflow_hdf5_static INTERFACE ${GAITFLOW_HDF5_STATIC_LIBRARY} ZLIB::ZLIB
    $<$<BOOL:${GAITFLOW_SZ_LIBRARY}>:${GAITFLOW_SZ_LIBRARY}> ${CMAKE_DL_LIBS} m)
  set(GAITFLOW_HDF5_LINK "$<IF:$<BOOL:$<TARGET_PROPERTY:GAITFLOW_STATIC_HDF5>>,gaitflow_hdf5_static,gaitflow_hdf5_shared>")
else()
  set(GAITFLOW_HDF5_LINK gaitflow_hdf5_shared)
endif()
target_link_libraries(gaitflow_engine PUBLIC TBB::tbb Eigen3::Eigen "$<BUILD_INTERFACE:${GAITFLOW_HDF5_LINK}>"
  ZLIB::ZLIB gaitflow_arch PRIVATE gaitflow_warnings)
foreach(_lib ${HDF5_C_LIBRARIES})  # an installed package's users: the shared library
  target_link_libraries(gaitflow_engine INTERFACE $<INSTALL_INTERFACE:${_lib}>)
endforeach()
target_compile_definitions(gaitflow_engine PUBLIC ${HDF5_C_DEFINITIONS})
if(GAITFLOW_WITH_MPI)
  # Only engine/distributed.cpp calls MPI and no header mentions it: PRIVATE, so users of the
  # installed package link the MPI library ($<LINK_ONLY:MPI::MPI_C>: the archive needs it) but get
  # neither its include paths and flags nor the define.
  target_link_libraries(gaitflow_engine PRIVATE MPI::MPI_C)
  target_compile_definitions(gaitflow_engine PRIVATE GAITFLOW_WITH_MPI=1)
endif()
# The fuzz targets reach the store and config code; the stage graph, progress, messages and MPI
# glue go without libFuzzer's coverage instrumentation (see GAITFLOW_NO_FUZZ_COVERAGE).
set_source_files_properties(stage_graph.cpp progress.cpp messages.cpp distributed.cpp
  PROPERTIES COMPILE_OPTIONS "${GAITFLOW_NO_FUZZ_COVERAGE}")
