#pragma once
// Ranks of a distributed run (MPI), or a single process.
//
// With -DGAITFLOW_WITH_MPI=ON, `mpirun -np K gaitflow sync ...` starts K processes (ranks);
// every rank reads the store (it must be on a filesystem they all see), runs its own oneTBB flow
// graph on its share of the work (a static one, mine(), or one drawn from a WorkCounter), and
// sends rank 0 its results (sync) or the names of the part files it wrote them to (sweep); rank 0
// alone commits the store. Without MPI (or under a plain `gaitflow ...`) there is one
// rank and every call here is a no-op, so the pipelines are written once for both.
//
// Failure: an exception on any rank is reported by that rank ("rank r of K: ...", with the work
// it held) and ends the whole job through MPI_Abort before rank 0 has written anything; a rank
// killed by a signal makes mpirun end the others. Either way the store is unchanged and a rerun
// resumes from the stages already stored.
#include <cstddef>
#include <string>
#include <vector>

namespace gaitflow::dist {

/// Starts MPI when built with it (MPI_THREAD_SERIALIZED: one thread at a time calls MPI, a
/// flow graph's worker included).
void init(int* argc, char*** argv);
/// Ends MPI (collectively); a no-op without it.
void finalize();
/// Ends every rank at once with `code` (MPI_Abort), after this rank's message is printed.
[[noreturn]] void abort_all(int code);

int rank();  ///< 0 .. size()-1
int size();  ///< number of ranks (1 without MPI)
/// Ranks on this rank's node (MPI_COMM_TYPE_SHARED; 1 without MPI).
int node_size();
/// Threads for work rank 0 does alone while the other ranks wait (after a distributed all-pairs
/// pass: the median, the paths, the store's compression): `threads` (resolved as
/// effective_threads does) times the ranks of its node, whose cores are idle then, at most the
/// node's hardware threads. `threads` itself elsewhere and in a single process.
int root_threads(int threads);
inline bool is_root() { return rank() == 0; }
bool built_with_mpi();

/// Whether work item `i` (of a list every rank enumerates in the same order) is this rank's:
/// round-robin, i mod size() == rank(). Static and deterministic for any K.
inline bool mine(std::size_t i) { return static_cast<int>(i % static_cast<std::size_t>(size())) == rank(); }

/// Element-wise sum of `data` over all ranks, into rank 0's `data` (others' are unchanged).
/// Used for matrices whose cells each rank fills only for its own work items (0 elsewhere):
/// x + 0 = x exactly, so rank 0 gets the single-process values bit for bit.
void sum_to_root(double* data, std::size_t n);
/// Every rank's `values` (the same length on all ranks), concatenated in rank order, on rank 0
/// (other ranks get an empty vector).
std::vector<double> gather_to_root(const std::vector<double>& values);
/// Every rank's `bytes` (any length), on rank 0 in rank order (other ranks get an empty vector).
std::vector<std::string> gather_strings_to_root(const std::string& bytes);
/// Rank 0's `bytes` on every rank.
void broadcast(std::string& bytes);
/// Blocks until every rank is here.
void barrier();

/// A shared counter of work items on rank 0, drawn by every rank in any order: next() returns
/// 0, 1, 2, ... over all ranks together, each value once (MPI_Fetch_and_op on a window of rank
/// 0, passive target: rank 0 need not call anything for the others to draw). Constructed and
/// closed collectively (close()); one that is destroyed unclosed (an exception on its way to
/// abort_all) frees nothing, since the other ranks are not there to free it with. One process:
/// a plain counter.
class WorkCounter {
 public:
  WorkCounter();
  ~WorkCounter() = default;
  void close();
  WorkCounter(const WorkCounter&) = delete;
  WorkCounter& operator=(const WorkCounter&) = delete;
  std::size_t next();

 private:
  long long local_ = 0;
  void* window_ = nullptr;  // MPI_Win, when distributed
};

/// Bytes this rank has sent to other ranks and received from them through the calls above
/// (payloads only, not MPI's own headers), for the cost model (docs/scaling.md).
std::size_t bytes_sent();
std::size_t bytes_received();
/// GAITFLOW_DEBUG set (not "0"): prints "gaitflow: rank r of K: <what>" on stderr.
void debug(const std::string& what);

/// What this rank holds now, for error messages ("all-pairs blocks 1, 3, 5 of set all").
void set_work(const std::string& what);
const std::string& work();

/// Fault injection for the failure tests: with GAITFLOW_FAULT="<rank>:<throw|kill>:<where>",
/// rank <rank> throws a DataError or kills itself (SIGKILL) when it reaches fault_point(where).
void fault_point(const char* where);

}  // namespace gaitflow::dist
