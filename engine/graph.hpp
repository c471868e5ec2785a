#pragma once
// Flow-graph helpers shared by the pipelines (oneTBB 2021 flow graph).
//
//  - run_in_arena(): runs a graph (or any parallel work) on exactly `threads` worker threads, so
//    `--threads N` means the same everywhere; graphs built inside attach to that arena.
//  - Indexed<T>: a message with its position in the input order; a sequencer_node keyed on the
//    index restores that order before a serial writer, which makes stores byte-identical for any
//    thread count.
#include <oneapi/tbb/flow_graph.h>
#include <oneapi/tbb/info.h>
#include <oneapi/tbb/task_arena.h>

#include <cstddef>
#include <memory>
#include <utility>

namespace gaitflow {

/// Worker threads for a `--threads` value: 0 means every core.
inline int effective_threads(int threads) {
  return threads > 0 ? threads : static_cast<int>(oneapi::tbb::info::default_concurrency());
}

/// Runs `fn` inside a task arena of `threads` threads (0 = all cores) and returns its result.
template <class F>
decltype(auto) run_in_arena(int threads, F&& fn) {
  oneapi::tbb::task_arena arena(effective_threads(threads));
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
  return oneapi::tbb::flow::sequencer_node<Indexed<T>>(
      g, [](const Indexed<T>& m) { return m.index; });
}

}  // namespace gaitflow
