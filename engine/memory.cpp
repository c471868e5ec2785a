#include "engine/memory.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>

namespace gaitflow {

void prefault(void* p, std::size_t bytes) noexcept {
#ifdef MADV_POPULATE_WRITE
  if (p == nullptr || bytes < kPrefaultMinBytes) return;
  static const std::uintptr_t page = [] {
    const long s = ::sysconf(_SC_PAGESIZE);
    return static_cast<std::uintptr_t>(s > 0 ? s : 4096);
  }();
  const auto a = reinterpret_cast<std::uintptr_t>(p);
  const std::uintptr_t first = (a + page - 1) & ~(page - 1), last = (a + bytes) & ~(page - 1);
  if (last > first) (void)::madvise(reinterpret_cast<void*>(first), last - first, MADV_POPULATE_WRITE);
#else
  (void)p;
  (void)bytes;
#endif
}

void warm_heap(std::size_t bytes) noexcept {
  void* p = std::malloc(bytes);
  if (p == nullptr) return;
  prefault(p, bytes);
  std::free(p);
}

void grow_prefaulted(std::vector<double>& v, std::size_t count) {
  if (v.size() >= count) return;
  std::vector<double>().swap(v);
  v.reserve(count);
  prefault(v.data(), count * sizeof(double));
  v.resize(count);
}

ThreadScratch::~ThreadScratch() {
  if (held_.kept() && held_.get().capacity() * sizeof(double) > kThreadKeepBytes) std::vector<double>().swap(held_.get());
}

}  // namespace gaitflow
