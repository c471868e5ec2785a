#include "engine/memory.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>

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

}  // namespace gaitflow
