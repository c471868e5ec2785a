// libFuzzer target for the sweep's grid parser (pipelines/sweep.cpp: parse_grid).
//
// A grid that parses must round-trip: its canonical text parses to the same canonical text and
// the same number of points, and its first and last points can be expanded.
#include <cstdlib>
#include <string>

#include "fuzz/fuzz_common.hpp"
#include "pipelines/sweep.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace gaitflow;
  fuzz::expect_only_gaitflow_errors([&] {
    const Grid g = parse_grid(std::string(fuzz::as_text(data, size)));
    const std::size_t n = g.points();
    if (n == 0 || n > kMaxGridPoints) std::abort();
    const std::string text = g.canonical();
    const Grid again = parse_grid(text);
    if (again.canonical() != text || again.points() != n) std::abort();
    (void)grid_point(g, 0, SyncParams{}, IdentifyParams{});
    (void)grid_point(g, n - 1, SyncParams{}, IdentifyParams{});
  });
  return 0;
}
