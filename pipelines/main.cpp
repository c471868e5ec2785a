#include "pipelines/cli.hpp"

#include "engine/distributed.hpp"

int main(int argc, char** argv) {
  gaitflow::dist::init(&argc, &argv);  // MPI builds: this process is one rank of mpirun's job
  const int rc = gaitflow::cli::main(argc, argv);
  gaitflow::dist::finalize();
  return rc;
}
