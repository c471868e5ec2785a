#pragma once
// Shared helpers of the compiled module gaitflow._core (bindings.cpp: arrays and errors;
// bindings_store.cpp: the store commands). Not part of the C++ API.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/messages.hpp"
#include "engine/progress.hpp"
#include "engine/stage_graph.hpp"

namespace gaitflow::python {

namespace py = pybind11;
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// What a long call has done so far, read by the waiting Python thread: the progress stages a
/// command's runner shows (RunHooks::watch), or one counter of work outside the runner (all_pairs).
class Watch {
 public:
  /// (name, done, total, unit) of every stage now open.
  using Entry = std::tuple<std::string, std::size_t, std::size_t, std::string>;
  void set_stages(const std::vector<const progress::Stage*>& s) {
    std::lock_guard lock(m_);
    stages_ = s;
  }
  /// A counter of its own ("all-pairs DSI", total, "pairs").
  void set_counter(std::string name, std::size_t total, std::string unit) {
    std::lock_guard lock(m_);
    name_ = std::move(name);
    unit_ = std::move(unit);
    total_ = total;
  }
  void set_done(std::size_t done) { done_.store(done, std::memory_order_relaxed); }
  std::vector<Entry> snapshot() const {
    std::lock_guard lock(m_);
    std::vector<Entry> out;
    for (const progress::Stage* s : stages_) out.emplace_back(s->name(), s->done(), s->total(), s->unit());
    if (total_ > 0) out.emplace_back(name_, done_.load(std::memory_order_relaxed), total_, unit_);
    return out;
  }
  /// The hooks to hand a command: `cancel` and this watcher.
  RunHooks hooks(const std::atomic<bool>& cancel) {
    RunHooks h;
    h.cancel = &cancel;
    h.watch = [this](const std::vector<const progress::Stage*>& s) { set_stages(s); };
    return h;
  }

 private:
  mutable std::mutex m_;
  std::vector<const progress::Stage*> stages_;
  std::string name_, unit_;
  std::size_t total_ = 0;
  std::atomic<std::size_t> done_{0};
};

/// Runs `work(cancel, watch)` on a worker thread with the GIL released, while the calling thread
/// waits and, every 0.1 s, checks for Ctrl-C (PyErr_CheckSignals) and calls `progress` (a Python
/// callable taking a list of (name, done, total, unit), or None). When either raises (Ctrl-C:
/// KeyboardInterrupt), the cancel flag is set, the worker stops at its next task boundary (the
/// engine's cancel path, as for SIGINT in `gaitflow sweep`; nothing is committed) and the
/// Python exception is re-raised. Engine errors come out as the matching gaitflow exceptions.
template <class Work>
auto run_interruptible(Work&& work, const py::object& progress) -> decltype(work(std::declval<std::atomic<bool>&>(),
                                                                                 std::declval<Watch&>())) {
  using R = decltype(work(std::declval<std::atomic<bool>&>(), std::declval<Watch&>()));
  std::atomic<bool> cancel{false};
  Watch watch;
  std::optional<R> result;
  std::exception_ptr failure;
  std::mutex m;
  std::condition_variable cv;
  bool finished = false;
  bool python_failed = false;
  py::object err_type, err_value, err_trace;
  {
    py::gil_scoped_release nogil;
    std::thread worker([&] {
      try {
        result.emplace(work(cancel, watch));
      } catch (...) {
        failure = std::current_exception();
      }
      std::lock_guard lock(m);
      finished = true;
      cv.notify_all();
    });
    while (true) {
      {
        std::unique_lock lock(m);
        if (cv.wait_for(lock, std::chrono::milliseconds(100), [&] { return finished; })) break;
      }
      if (python_failed) continue;  // cancelled: wait for the worker to stop
      py::gil_scoped_acquire gil;
      try {
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
        if (!progress.is_none()) progress(watch.snapshot());
      } catch (py::error_already_set& e) {
        python_failed = true;
        cancel.store(true);
        err_type = e.type();
        err_value = e.value();
        err_trace = e.trace();
      }
    }
    worker.join();
  }
  if (python_failed) {
    PyErr_Restore(err_type.release().ptr(), err_value.release().ptr(), err_trace.release().ptr());
    throw py::error_already_set();
  }
  if (failure) std::rethrow_exception(failure);
  return std::move(*result);
}

/// run_interruptible for a command whose options carry RunHooks (sync, train, identify): the
/// hooks get the cancel flag and the progress watcher, then `command(opt)` runs.
template <class Options, class Command>
auto run_command(Options& opt, Command&& command, const py::object& progress) {
  return run_interruptible(
      [&](const std::atomic<bool>& cancel, Watch& w) {
        opt.hooks = w.hooks(cancel);
        return command(opt);
      },
      progress);
}

/// A row-major matrix as a new numpy array of `shape` (default: rows x cols).
inline py::array_t<double> to_numpy(const RowMatrix& m, std::vector<py::ssize_t> shape = {}) {
  if (shape.empty()) shape = {static_cast<py::ssize_t>(m.rows()), static_cast<py::ssize_t>(m.cols())};
  py::array_t<double> a(shape);
  std::copy(m.data(), m.data() + m.size(), a.mutable_data());
  return a;
}
template <class T>
py::array_t<T> to_numpy(const std::vector<T>& v, std::vector<py::ssize_t> shape = {}) {
  if (shape.empty()) shape = {static_cast<py::ssize_t>(v.size())};
  py::array_t<T> a(shape);
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

/// A numpy array's values as a RowMatrix of `rows` x `cols` (the caller has checked the size).
inline RowMatrix to_matrix(const DoubleArray& a, Eigen::Index rows, Eigen::Index cols) {
  return Eigen::Map<const RowMatrix>(a.data(), rows, cols);
}

/// Throws UsageError unless `a` has `ndim` dimensions; `what` names the argument and its layout.
inline void require_ndim(const DoubleArray& a, py::ssize_t ndim, const std::string& what) {
  if (a.ndim() != ndim) {
    std::string shape = "(";
    for (py::ssize_t k = 0; k < a.ndim(); ++k) shape += (k ? ", " : "") + std::to_string(a.shape(k));
    throw UsageError(what + ": expected " + std::to_string(ndim) + " dimensions, got shape " + shape +
                     (a.ndim() == 1 ? ",)" : ")"));
  }
}

/// Throws UsageError unless 0 <= threads <= kMaxThreads (the CLI's --threads rule).
inline void check_threads(int threads) {
  if (threads < 0 || threads > kMaxThreads)
    throw UsageError("threads: " + std::to_string(threads) + " is outside 0.." + std::to_string(kMaxThreads) +
                     " (0 = every core)");
}

/// Joints (T, 15, 3) from numpy.
Joints joints_from_numpy(const DoubleArray& a, double fps);

/// Registers the store-level functions (bindings_store.cpp).
void add_store_functions(py::module_& m);

}  // namespace gaitflow::python
