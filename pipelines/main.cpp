#include <hdf5.h>
#include <malloc.h>

#include "pipelines/cli.hpp"

#include "engine/distributed.hpp"

int main(int argc, char** argv) {
  // Freed blocks up to 32 MiB stay in the process for the next allocation instead of going back
  // to the kernel (glibc's default: blocks from 128 KiB on are mmap'd and unmapped at free, the
  // threshold only creeping up as they are freed): a fresh page costs a page fault, about 10 us
  // on the development VM, and a command allocates and frees matrices of the same sizes over
  // and over (a 6-point sweep: 8,800 -> 7,000 faults). At most 128 MiB of free heap top is kept.
  (void)mallopt(M_MMAP_THRESHOLD, 32 << 20);
  (void)mallopt(M_TRIM_THRESHOLD, 128 << 20);
  // Before any HDF5 use: no libhdf5 clean-up at exit, which crashes after a failed write (a full
  // disk) in libhdf5 1.10; every store file is committed or deleted explicitly (engine/store.cpp).
  (void)H5dont_atexit();
  gaitflow::dist::init(&argc, &argv);  // MPI builds: this process is one rank of mpirun's job
  const int rc = gaitflow::cli::main(argc, argv);
  gaitflow::dist::finalize();
  return rc;
}
