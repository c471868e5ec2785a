#pragma once
// Fresh memory without a page fault per page.
//
// A page of fresh memory is mapped by the kernel at its first touch: one page fault per 4 KiB,
// about 9 us each on the development VM (a paravirtualised guest: every fault exits to the
// host), where mapping the same pages in one madvise(MADV_POPULATE_WRITE) call costs about
// 0.9 us a page (docs/performance.md, "Sweeps"). A 6-point sweep of the paper set took ~6,800
// faults, the serial ones (its start: the postures read into fresh matrices; its end: the tests
// of every point moved into one vector each) a fifth of its serial time.
#include <cstddef>
#include <memory>
#include <vector>

namespace gaitflow {

/// Maps the whole pages inside [p, p + bytes) writable now (Linux 5.14 or later:
/// MADV_POPULATE_WRITE; elsewhere, or for less than kPrefaultMinBytes, nothing). Contents are
/// unchanged (the pages may be in use: populating a mapped page is a no-op), so it is only ever a
/// hint: whatever it cannot do is left to the page faults it would have saved.
void prefault(void* p, std::size_t bytes) noexcept;

/// Below this a range is not worth the system call (a few pages fault as fast).
inline constexpr std::size_t kPrefaultMinBytes = 16 * 1024;

/// Maps `bytes` of the calling thread's malloc arena now: a block allocated, prefaulted and freed,
/// so the thread's next allocations up to that size find their pages mapped (glibc keeps freed
/// blocks up to M_TRIM_THRESHOLD, pipelines/main.cpp). For a thread about to allocate fresh
/// memory in many small pieces: a worker's first task (the sweep's kernel timing).
void warm_heap(std::size_t bytes) noexcept;

/// Grows `v` to at least `count` elements, its new memory mapped in one call (prefault); the
/// contents after a growth are zeros, not the old ones.
void grow_prefaulted(std::vector<double>& v, std::size_t count);

/// This thread's T for the span of one holder, kept for the thread's next holder: a task that
/// needs the same temporary over and over finds its memory mapped. A holder is exclusive: a
/// nested one on the same thread (another task run while this one waits) gets a T of its own.
template <class T>
class ThreadHeld {
 public:
  ThreadHeld() {
    Slot& s = slot();
    if (s.held) {
      own_ = std::make_unique<T>();
      value_ = own_.get();
    } else {
      s.held = true;
      value_ = &s.value;
    }
  }
  ~ThreadHeld() {
    if (!own_) slot().held = false;
  }
  ThreadHeld(const ThreadHeld&) = delete;
  ThreadHeld& operator=(const ThreadHeld&) = delete;
  T& get() { return *value_; }
  /// Whether get() is the thread's kept T (not a nested holder's own).
  bool kept() const { return !own_; }

 private:
  struct Slot {
    T value{};
    bool held = false;
  };
  static Slot& slot() {
    thread_local Slot s;
    return s;
  }
  T* value_ = nullptr;
  std::unique_ptr<T> own_;
};

/// Above this a kept ThreadHeld value's memory is released when its holder ends.
inline constexpr std::size_t kThreadKeepBytes = std::size_t{32} << 20;

/// `count` doubles of this thread's scratch memory for the span of one holder (contents
/// unspecified; a ThreadHeld vector): a left-out model's synchronised cycles.
class ThreadScratch {
 public:
  explicit ThreadScratch(std::size_t count) { grow_prefaulted(held_.get(), count); }
  ~ThreadScratch();
  double* data() { return held_.get().data(); }

 private:
  ThreadHeld<std::vector<double>> held_;
};

}  // namespace gaitflow
