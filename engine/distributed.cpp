#include "engine/distributed.hpp"

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <thread>

#include "engine/errors.hpp"
#include "engine/graph.hpp"

#if defined(GAITFLOW_WITH_MPI)
// The C API only: Open MPI's mpi.h otherwise pulls in its deprecated C++ bindings.
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace gaitflow::dist {

namespace {
int g_rank = 0, g_size = 1, g_node_size = 1;
#if defined(GAITFLOW_WITH_MPI)
bool g_started = false;
#endif
std::string g_work;
std::size_t g_sent = 0, g_received = 0;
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
  // Serialized: MPI is called by one thread at a time, not always the main one (a sync stage's
  // all-pairs pass draws its blocks and sums its matrix from a oneTBB worker).
  MPI_Init_thread(argc, argv, MPI_THREAD_SERIALIZED, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_size);
  MPI_Comm node;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &node);
  MPI_Comm_size(node, &g_node_size);
  MPI_Comm_free(&node);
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

void abort_all(int code) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_started && g_size > 1) {
    // What this rank wrote last (its error message) travels to mpirun through its daemon's I/O
    // forwarding; MPI_Abort makes mpirun kill every rank, and on a busy machine the message was
    // sometimes lost on the way (a CI run of test_mpi saw no "rank 1 of 2: error: ..." line).
    // Flush, then give the forwarding a moment before the abort.
    std::fflush(stdout);
    std::fflush(stderr);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    MPI_Abort(MPI_COMM_WORLD, code);
  }
#endif
  std::exit(code);
}

int rank() { return g_rank; }
int size() { return g_size; }
int node_size() { return g_node_size; }

int root_threads(int threads) {
  const int t = effective_threads(threads);
  if (g_size <= 1 || g_rank != 0 || g_node_size <= 1) return t;
  const int hw = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  return std::max(t, std::min(t * g_node_size, hw));
}

void sum_to_root(double* data, std::size_t n) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size <= 1) return;
  // In pieces of at most INT_MAX elements (MPI counts are int).
  constexpr std::size_t kPiece = static_cast<std::size_t>(std::numeric_limits<int>::max());
  (g_rank == 0 ? g_received : g_sent) += n * sizeof(double) * (g_rank == 0 ? static_cast<std::size_t>(g_size - 1) : 1);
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
    if (g_rank == 0) g_received += values.size() * sizeof(double) * static_cast<std::size_t>(g_size - 1);
    else g_sent += values.size() * sizeof(double);
    MPI_Gather(values.data(), static_cast<int>(values.size()), MPI_DOUBLE, all.data(), static_cast<int>(values.size()),
               MPI_DOUBLE, 0, MPI_COMM_WORLD);
    return all;
  }
#endif
  return values;
}

std::vector<std::string> gather_strings_to_root(const std::string& bytes) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size > 1) {
    if (bytes.size() > static_cast<std::size_t>(std::numeric_limits<int>::max()))
      throw DataError("rank " + std::to_string(g_rank) + ": " + std::to_string(bytes.size()) +
                      " bytes to send to rank 0, more than one MPI message holds");
    int n = static_cast<int>(bytes.size());
    std::vector<int> counts(g_rank == 0 ? static_cast<std::size_t>(g_size) : 0), offsets(counts.size());
    MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, MPI_COMM_WORLD);
    std::string all;
    if (g_rank == 0) {
      std::size_t total = 0;
      for (std::size_t q = 0; q < counts.size(); ++q) {
        if (total > static_cast<std::size_t>(std::numeric_limits<int>::max()))
          throw DataError("rank 0: the ranks' results exceed one MPI message");
        offsets[q] = static_cast<int>(total);
        total += static_cast<std::size_t>(counts[q]);
      }
      all.resize(total);
      g_received += total - bytes.size();
    } else {
      g_sent += bytes.size();
    }
    MPI_Gatherv(bytes.data(), n, MPI_CHAR, all.data(), counts.data(), offsets.data(), MPI_CHAR, 0, MPI_COMM_WORLD);
    std::vector<std::string> out;
    for (std::size_t q = 0; q < counts.size(); ++q)
      out.push_back(all.substr(static_cast<std::size_t>(offsets[q]), static_cast<std::size_t>(counts[q])));
    return out;
  }
#endif
  return {bytes};
}

void broadcast(std::string& bytes) {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size <= 1) return;
  unsigned long long n = bytes.size();
  MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
  if (n > static_cast<unsigned long long>(std::numeric_limits<int>::max()))
    throw DataError("broadcast of " + std::to_string(n) + " bytes: more than one MPI message holds");
  bytes.resize(static_cast<std::size_t>(n));
  MPI_Bcast(bytes.data(), static_cast<int>(n), MPI_CHAR, 0, MPI_COMM_WORLD);
  (g_rank == 0 ? g_sent : g_received) += bytes.size() * (g_rank == 0 ? static_cast<std::size_t>(g_size - 1) : 1);
#else
  (void)bytes;
#endif
}

WorkCounter::WorkCounter() {
#if defined(GAITFLOW_WITH_MPI)
  if (g_size > 1) {
    // MPI_Win_allocate (not Win_create): on one node Open MPI then uses its shared-memory window
    // (osc sm), whose atomics need no progress from rank 0.
    long long* base = nullptr;
    auto* win = new MPI_Win;
    MPI_Win_allocate(g_rank == 0 ? static_cast<MPI_Aint>(sizeof(long long)) : 0, sizeof(long long), MPI_INFO_NULL,
                     MPI_COMM_WORLD, &base, win);
    if (g_rank == 0) {
      MPI_Win_lock(MPI_LOCK_EXCLUSIVE, 0, 0, *win);
      *base = 0;
      MPI_Win_unlock(0, *win);
    }
    MPI_Barrier(MPI_COMM_WORLD);
    MPI_Win_lock_all(0, *win);
    window_ = win;
  }
#endif
}

void WorkCounter::close() {
#if defined(GAITFLOW_WITH_MPI)
  if (window_ != nullptr) {
    auto* win = static_cast<MPI_Win*>(window_);
    MPI_Win_unlock_all(*win);
    MPI_Win_free(win);
    delete win;
    window_ = nullptr;
  }
#endif
}

std::size_t WorkCounter::next() {
#if defined(GAITFLOW_WITH_MPI)
  if (window_ != nullptr) {
    auto* win = static_cast<MPI_Win*>(window_);
    const long long one = 1;
    long long got = 0;
    MPI_Fetch_and_op(&one, &got, MPI_LONG_LONG, 0, 0, MPI_SUM, *win);
    MPI_Win_flush(0, *win);
    g_sent += sizeof one;
    g_received += sizeof got;
    return static_cast<std::size_t>(got);
  }
#endif
  return static_cast<std::size_t>(local_++);
}

std::size_t bytes_sent() { return g_sent; }
std::size_t bytes_received() { return g_received; }

void debug(const std::string& what) {
  static const bool on = [] {
    const char* e = std::getenv("GAITFLOW_DEBUG");
    return e != nullptr && *e != '\0' && std::string(e) != "0";
  }();
  if (on) std::fprintf(stderr, "gaitflow: rank %d of %d: %s\n", g_rank, g_size, what.c_str());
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
