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

/// `count` doubles of this thread's scratch memory for the span of one holder (contents
/// unspecified), kept for the thread's next holder: a task that needs the same temporary over
/// and over (a left-out model's synchronised cycles) finds its pages mapped. A holder is
/// exclusive: a nested one on the same thread (another task run while this one waits) gets
/// memory of its own. Above 32 MiB the memory is released when its holder ends.
class ThreadScratch {
 public:
  explicit ThreadScratch(std::size_t count);
  ~ThreadScratch();
  ThreadScratch(const ThreadScratch&) = delete;
  ThreadScratch& operator=(const ThreadScratch&) = delete;
  double* data() { return buf_->data(); }

 private:
  std::vector<double>* buf_ = nullptr;
  bool owns_ = false;
};

}  // namespace gaitflow
