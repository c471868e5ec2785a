#include <hdf5.h>

#include "pipelines/cli.hpp"

#include "engine/distributed.hpp"

int main(int argc, char** argv) {
  // Before any HDF5 use: no libhdf5 clean-up at exit, which crashes after a failed write (a full
  // disk) in libhdf5 1.10; every store file is committed or deleted explicitly (engine/store.cpp).
  (void)H5dont_atexit();
  gaitflow::dist::init(&argc, &argv);  // MPI builds: this process is one rank of mpirun's job
  const int rc = gaitflow::cli::main(argc, argv);
  gaitflow::dist::finalize();
  return rc;
}
