#pragma once
// The paper set's resampled PCA cycles (b = 36, every component) and their stored all-pairs
// distances (sync --D 30 --mu 0.05, cyclic), for the kernels' real-data tests (test_dsi,
// test_dsi_pair): cycle(n, b) is cycle n's first b components, F x b row-major.
#include <string>
#include <utility>
#include <vector>

#include "engine/store.hpp"
#include "tests_common.hpp"

namespace gaitflow::test {

struct PaperCycles {
  int F = 0, N = 0;
  RowMatrix dist;                 ///< the distances `sync` stored
  std::vector<double> resampled;  ///< N x F x 36

  /// Copies the ingested paper set into `dir`, syncs it at b = 36 and reads the result back.
  explicit PaperCycles(const TempDir& dir) {
    const std::string store = dir / "paper.h5";
    gaitflow::copy_store(shared_paper_store(), store);
    REQUIRE(run_cli("sync --store " + store + " --b 36 --D 30 --mu 0.05 --threads 2") == 0);
    const Store s = Store::open_read(store);
    const auto keys = s.list("/sync");
    REQUIRE(keys.size() == 1);
    const std::string g = "/sync/" + keys[0];
    REQUIRE(s.read_attr_i64(g, "b") == 36);
    F = static_cast<int>(s.read_attr_i64(g, "F"));
    resampled = s.read_f64(g + "/resampled").data;
    dist = s.read_matrix(g + "/distance");
    N = static_cast<int>(dist.rows());
    REQUIRE(N > 10);
    REQUIRE(resampled.size() == static_cast<std::size_t>(N) * static_cast<std::size_t>(F) * 36);
  }
  /// The first b components of cycle n, F x b row-major.
  std::vector<double> cycle(int n, int b) const {
    std::vector<double> x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
    for (int p = 0; p < F; ++p)
      for (int k = 0; k < b; ++k)
        x[static_cast<std::size_t>(p * b + k)] =
            resampled[(static_cast<std::size_t>(n) * F + static_cast<std::size_t>(p)) * 36 + k];
    return x;
  }
  /// The pairs the tests check: both ends of the set and two inside it.
  std::vector<std::pair<int, int>> pairs() const { return {{0, 1}, {N - 1, 0}, {N / 2, N / 3}, {7, N - 5}}; }
};

}  // namespace gaitflow::test
