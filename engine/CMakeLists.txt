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
target_link_libraries(gaitflow_engine PUBLIC TBB::tbb Eigen3::Eigen ${HDF5_C_LIBRARIES} ZLIB::ZLIB gaitflow_arch
  PRIVATE gaitflow_warnings)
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
