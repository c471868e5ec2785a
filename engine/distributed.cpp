#include "engine/distributed.hpp"

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "engine/errors.hpp"

#if defined(GAITFLOW_WITH_MPI)
// The C API only: Open MPI's mpi.h otherwise pulls in its deprecated C++ bindings.
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace gaitflow::dist {

namespace {
int g_rank = 0, g_size = 1;
#if defined(GAITFLOW_WITH_MPI)
bool g_started = false;
#endif
std::string g_work;
}  // namespace

bool built_with_mpi() {
#if defined(GAITFLOW_WITH_MPI)
  return true;
#else
  return false;
#endif
}

void init(int* argc, char*** argv) {
#if defined(GAITFLOW_WITH_MPI)
  // Only when a launcher started this process (mpirun/mpiexec, srun, a PMI/PMIx server) or
  // GAITFLOW_MPI=1 asks for it: a singleton MPI_Init costs about half a second per command.
  bool launched = false;
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE", "GAITFLOW_MPI"})
    if (const char* e = std::getenv(v); e && *e && std::string(e) != "0") launched = true;
  if (!launched) return;
  int provided = 0;
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_size);
  g_started = true;
#else
  (void)argc;
  (void)argv;
#endif
}

void finalize() {
#if defined(GAITFLOW_WITH_MPI)
  if (g_started) MPI_Finalize();
  g_started = false;
#endif
}

namespace {
std::vector<std::string> g_remove_on_abort;
}

void remove_on_abort(const std::string& path) {
  if (path.empty()) g_remove_on_abort.clear();
  else g_remove_on_abort.push_back(path);
}

void abort_all(int code) {
  for (const auto& p : g_remove_on_abort) std::remove(p.c_str());
#if defined(GAITFLOW_WITH_MPI)
  if (g_started && g_size > 1) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::exit(code);
}

int rank() { return g_rank; }
int size() { return g_size; }

void sum_to_root(double* data, std::size_t n) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size <= 1) return;
  // In pieces of at most INT_MAX elements (MPI counts are int).
  constexpr std::size_t kPiece = static_cast<std::size_t>(std::numeric_limits<int>::max());
  for (std::size_t off = 0; off < n; off += kPiece) {
    const int count = static_cast<int>(std::min(kPiece, n - off));
    if (g_rank == 0) MPI_Reduce(MPI_IN_PLACE, data + off, count, MPI_DOUBLE, MPI_SUM, 0, MPI_COMM_WORLD);
    else MPI_Reduce(data + off, nullptr, count, MPI_DOUBLE, MPI_SUM, 0, MPI_COMM_WORLD);
  }
#else
  (void)data;
  (void)n;
#endif
}

std::vector<double> gather_to_root(const std::vector<double>& values) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size > 1) {
    std::vector<double> all(g_rank == 0 ? values.size() * static_cast<std::size_t>(g_size) : 0);
    MPI_Gather(values.data(), static_cast<int>(values.size()), MPI_DOUBLE, all.data(), static_cast<int>(values.size()),
               MPI_DOUBLE, 0, MPI_COMM_WORLD);
    return all;
  }
#endif
  return values;
}

void barrier() {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size > 1) MPI_Barrier(MPI_COMM_WORLD);
#endif
}

void fault_point(const char* where) {
  const char* e = std::getenv("GAITFLOW_FAULT");
  if (!e || !*e) return;
  const std::string spec = e;
  const std::size_t a = spec.find(':'), b = spec.find(':', a == std::string::npos ? a : a + 1);
  if (a == std::string::npos || b == std::string::npos) return;
  if (spec.substr(0, a) != std::to_string(g_rank) || spec.substr(b + 1) != where) return;
  if (spec.substr(a + 1, b - a - 1) == "kill") std::raise(SIGKILL);
  throw DataError("fault injected by GAITFLOW_FAULT at " + std::string(where));
}

void set_work(const std::string& what) { g_work = what; }
const std::string& work() { return g_work; }

}  // namespace gaitflow::dist
