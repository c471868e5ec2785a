#pragma once
// Flow-graph helpers shared by the pipelines (oneTBB 2021 flow graph).
//
//  - run_in_arena(): runs a graph (or any parallel work) on `threads` worker threads (at most the
//    machine's), so `--threads N` means the same everywhere; graphs built inside attach to that arena.
//  - Indexed<T>: a message with its position in the input order; a sequencer_node keyed on the
//    index restores that order before a serial writer, which makes stores byte-identical for any
//    thread count.
#include <oneapi/tbb/flow_graph.h>
#include <oneapi/tbb/info.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <cstddef>
#include <memory>
#include <utility>

namespace gaitflow {

/// The largest `--threads` value accepted (the CLI rejects more with exit 2). Results never depend
/// on the thread count and a count above the cores is clamped to them (effective_threads), so the
/// bound only turns nonsense into a usage error: 70,000 or more once crashed oneTBB's allocator
/// (review D6), and 4096 is above the hardware threads of any machine gaitflow runs on.
inline constexpr int kMaxThreads = 4096;

/// Threads this process can run at once: oneTBB's default concurrency (the CPUs of its affinity
/// mask, or its cgroup's quota).
inline int hardware_threads() { return static_cast<int>(oneapi::tbb::info::default_concurrency()); }

/// Worker threads for a `--threads` value: 0 means every core, and a count above the cores is
/// clamped to them. More threads than cores would only oversubscribe the machine (oneTBB warns
/// that it cannot add the workers) and never change a result.
inline int effective_threads(int threads) {
  const int hw = hardware_threads();
  return threads > 0 ? std::min(threads, hw) : hw;
}

/// Runs `fn` inside a task arena of effective_threads(threads) threads and returns its result.
/// Called from inside an arena of that many threads already (a stage of the stage graph running
/// its own parallel work), `fn` runs in that arena, isolated (the calling thread takes only the
/// tasks `fn` spawns while it waits, never another stage's): a nested arena would hold only the
/// thread that entered it and the arena's idle workers, not the threads waiting in the outer
/// arena, so a stage run by a worker while the command's thread waited in the outer graph got
/// one core of two (`sync --force` at N = 2,000: 26.7 s at 50% CPU, 14.4 s with both cores).
template <class F>
decltype(auto) run_in_arena(int threads, F&& fn) {
  const int want = effective_threads(threads);
  if (oneapi::tbb::this_task_arena::current_thread_index() != oneapi::tbb::task_arena::not_initialized &&
      oneapi::tbb::this_task_arena::max_concurrency() == want)
    return oneapi::tbb::this_task_arena::isolate(std::forward<F>(fn));
  oneapi::tbb::task_arena arena(want);
  return arena.execute(std::forward<F>(fn));
}

/// A payload tagged with its index in the input sequence.
template <class T>
struct Indexed {
  std::size_t index = 0;
  std::shared_ptr<const T> value;
};

/// Sequencer that releases Indexed<T> messages in index order (0, 1, 2, ...).
template <class T>
oneapi::tbb::flow::sequencer_node<Indexed<T>> make_sequencer(oneapi::tbb::flow::graph& g) {
  return oneapi::tbb::flow::sequencer_node<Indexed<T>>(g, [](const Indexed<T>& m) { return m.index; });
}

}  // namespace gaitflow

namespace gaitflow {

/// Runs fn(i) for every i in [0, n) as the tasks of a flow graph: an input_node emits the
/// indices, a limiter_node keeps at most `max_in_flight` of them in flight (memory stays bounded
/// whatever n is), a function_node runs them in parallel. fn must write only its own slot i of a
/// pre-sized output, so the results do not depend on the schedule. Exceptions thrown by fn come
/// out of here (the graph is cancelled). Call inside run_in_arena() to fix the thread count.
template <class F>
void graph_for_each(std::size_t n, std::size_t max_in_flight, F&& fn) {
  namespace flow = oneapi::tbb::flow;
  if (n == 0) return;
  flow::graph g;
  std::size_t next = 0;
  flow::input_node<std::size_t> source(g, [&](oneapi::tbb::flow_control& fc) -> std::size_t {
    if (next >= n) {
      fc.stop();
      return 0;
    }
    return next++;
  });
  flow::limiter_node<std::size_t> limit(g, max_in_flight > 0 ? max_in_flight : 1);
  flow::function_node<std::size_t, flow::continue_msg> work(g, flow::unlimited, [&](std::size_t i) {
    fn(i);
    return flow::continue_msg{};
  });
  flow::make_edge(source, limit);
  flow::make_edge(limit, work);
  flow::make_edge(work, limit.decrementer());
  source.activate();
  g.wait_for_all();
}

}  // namespace gaitflow
