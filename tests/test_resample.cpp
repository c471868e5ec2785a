// method.md §5: cubic-spline resampling (nodes/resample.hpp).
//
// Measured errors of the natural cubic spline (GCC 12, x86-64), recorded here so that the bounds
// below are understood, not guessed:
//  * sin over one period, n = 100 knots, F = 137: max error 4.0e-8 (ends 1.0e-8). sin'' = 0 at
//    both ends, so the natural end condition is exact for it.
//  * cos over one period (same grid): interior 1.4e-7 but 1.05e-4 in the end intervals, because
//    cos'' = -1 ≠ 0 at the ends: the natural end condition's error, decaying inward.
//  * cubic 2u³ − 3u² + u/2 + 1, u = x/n, n = 20: max error by distance d (knots) from the nearer
//    end: d=0: 7.3e-4, 1: 2.0e-4, 2: 5.3e-5, 3: 1.4e-5, 4: 3.8e-6, 5: 9.9e-7, 6: 2.7e-7
//    (a factor ≈ 2 − √3 ≈ 0.27 per knot).
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "engine/errors.hpp"
#include "nodes/resample.hpp"
#include "tests_common.hpp"

using gaitflow::DataError;
using gaitflow::default_frames;
using gaitflow::resample_cycle;
using gaitflow::RowMatrix;

namespace {

const double kPi = std::acos(-1.0);

/// (n+1) x cols matrix with Y(i, c) = f(i, c) at knots i = 0..n.
template <class Fn>
RowMatrix knots(int n, int cols, Fn f) {
  RowMatrix Y(n + 1, cols);
  for (int i = 0; i <= n; ++i)
    for (int c = 0; c < cols; ++c) Y(i, c) = f(static_cast<double>(i), c);
  return Y;
}

/// Sample phase of row p: x_p = p·n/F.
double phase(int p, int n, int F) { return static_cast<double>(p) * n / static_cast<double>(F); }

}  // namespace

TEST_CASE("resample reproduces linear functions exactly", "[resample]") {
  // Several columns with different slopes and large offsets; F below, at and above n.
  const auto lin = [](double x, int c) { return 1000.0 * c - 3.5 + (0.25 - 0.75 * c) * x; };
  for (int n : {2, 3, 10, 99}) {
    const RowMatrix Y = knots(n, 4, lin);
    for (int F : {2, 3, n, n + 1, 2 * n + 7, 137}) {
      if (F < 2) continue;
      const RowMatrix R = resample_cycle(Y, F);
      REQUIRE(R.rows() == F);
      REQUIRE(R.cols() == 4);
      double err = 0;
      for (int p = 0; p < F; ++p)
        for (int c = 0; c < 4; ++c) err = std::max(err, std::abs(R(p, c) - lin(phase(p, n, F), c)));
      INFO("n = " << n << ", F = " << F);
      CHECK(err < 1e-12 * 3000.0);  // relative to the largest value (~3000)
    }
  }
  // The identity x -> x shows the sample phases themselves: row p is at p·n/F.
  const RowMatrix R = resample_cycle(knots(7, 1, [](double x, int) { return x; }), 5);
  for (int p = 0; p < 5; ++p) CHECK(std::abs(R(p, 0) - 7.0 * p / 5.0) < 1e-13);
}

TEST_CASE("resample interpolates the knots exactly", "[resample]") {
  // Arbitrary, non-smooth data.
  const int n = 23;
  const RowMatrix Y = knots(n, 3, [](double x, int c) {
    return std::sin(3.1 * x + c) * std::exp(0.05 * x) + (static_cast<int>(x) % 3 == 0 ? 1.0 : 0.0);
  });
  SECTION("F = n: the samples are the frames a..b-1") {
    const RowMatrix R = resample_cycle(Y, n);
    CHECK((R - Y.topRows(n)).cwiseAbs().maxCoeff() < 1e-12);
  }
  SECTION("F = 2n: every other sample is a frame, the others are not") {
    const RowMatrix R = resample_cycle(Y, 2 * n);
    double at_knots = 0, midpoints_moved = 0;
    for (int p = 0; p < 2 * n; ++p) {
      if (p % 2 == 0) at_knots = std::max(at_knots, (R.row(p) - Y.row(p / 2)).cwiseAbs().maxCoeff());
      else midpoints_moved = std::max(midpoints_moved, (R.row(p) - Y.row(p / 2)).cwiseAbs().maxCoeff());
    }
    CHECK(at_knots < 1e-12);
    CHECK(midpoints_moved > 0.1);
  }
  SECTION("the closing frame b is a knot: changing it changes the end of the cycle") {
    RowMatrix Y2 = Y;
    Y2(n, 0) += 1.0;
    const RowMatrix R1 = resample_cycle(Y, 4 * n), R2 = resample_cycle(Y2, 4 * n);
    CHECK(std::abs(R2(4 * n - 1, 0) - R1(4 * n - 1, 0)) > 0.1);   // x = n - 1/4
    CHECK(R2.row(0) == R1.row(0));                                // x = 0 is a knot
    CHECK((R2.col(1) - R1.col(1)).cwiseAbs().maxCoeff() == 0.0);  // other columns untouched
  }
}

TEST_CASE("resample of a smooth periodic function", "[resample]") {
  const int n = 100, F = 137;
  const auto f = [&](double x, int c) {
    const double t = 2 * kPi * x / n;
    return c == 0 ? std::sin(t) : std::cos(t);
  };
  const RowMatrix R = resample_cycle(knots(n, 2, f), F);
  double sin_interior = 0, sin_ends = 0, cos_interior = 0, cos_ends = 0;
  for (int p = 0; p < F; ++p) {
    const double x = phase(p, n, F);
    const bool end = x < 5.0 || x > n - 5.0;
    double& es = end ? sin_ends : sin_interior;
    double& ec = end ? cos_ends : cos_interior;
    es = std::max(es, std::abs(R(p, 0) - f(x, 0)));
    ec = std::max(ec, std::abs(R(p, 1) - f(x, 1)));
  }
  INFO("sin interior " << sin_interior << ", ends " << sin_ends << "; cos interior " << cos_interior << ", ends "
                       << cos_ends);
  CHECK(sin_interior < 1e-5);
  CHECK(sin_ends < 1e-5);
  CHECK(sin_interior < 1e-7);  // measured 4.0e-8: O(h^4) accuracy
  // cos'' != 0 at the ends, so the natural end condition costs accuracy there (measured 1.05e-4),
  // but not in the interior (measured 1.4e-7).
  CHECK(cos_interior < 1e-6);
  CHECK(cos_ends < 5e-4);
  CHECK(cos_ends > 1e-5);  // natural (S'' = 0) ends, not a periodic or not-a-knot spline
}

TEST_CASE("resample of a cubic polynomial: exact inside, natural end effects", "[resample]") {
  const int n = 20, F = 7 * n + 3;
  const auto f = [&](double x, int) {
    const double u = x / n;
    return 2 * u * u * u - 3 * u * u + 0.5 * u + 1;
  };
  const RowMatrix R = resample_cycle(knots(n, 1, f), F);
  std::vector<double> by_dist(n / 2 + 1, 0.0);  // max error by whole knots from the nearer end
  for (int p = 0; p < F; ++p) {
    const double x = phase(p, n, F);
    const auto d = static_cast<std::size_t>(std::min(x, n - x));
    by_dist[d] = std::max(by_dist[d], std::abs(R(p, 0) - f(x, 0)));
  }
  std::ostringstream measured;
  for (std::size_t d = 0; d < by_dist.size(); ++d) measured << " d" << d << ": " << by_dist[d];
  INFO("max error by distance from the nearer end:" << measured.str());
  double interior = 0;
  for (std::size_t d = 4; d < by_dist.size(); ++d) interior = std::max(interior, by_dist[d]);
  CHECK(interior < 1e-5);    // measured 3.8e-6, at 4 knots from an end
  CHECK(by_dist[0] < 2e-3);  // measured 7.3e-4 in the end intervals
  CHECK(by_dist[0] > 1e-4);  // a natural spline cannot reproduce f'' != 0 at the ends
  for (std::size_t d = 1; d < 7; ++d) {
    // The end error decays by about 2 - sqrt(3) = 0.27 per knot.
    CHECK(by_dist[d] < 0.45 * by_dist[d - 1]);
  }
}

TEST_CASE("resample is thread-safe", "[resample][threads]") {
  const int n = 60, F = 91;
  std::vector<RowMatrix> inputs, serial;
  for (int k = 0; k < 8; ++k) {
    inputs.push_back(knots(n, 36, [k](double x, int c) { return std::sin(0.1 * x * (k + 1) + c); }));
    serial.push_back(resample_cycle(inputs.back(), F));
  }
  std::vector<RowMatrix> parallel(inputs.size());
  std::vector<std::thread> threads;
  for (std::size_t k = 0; k < inputs.size(); ++k)
    threads.emplace_back([&, k] {
      for (int rep = 0; rep < 20; ++rep) parallel[k] = resample_cycle(inputs[k], F);
    });
  for (std::thread& t : threads) t.join();
  for (std::size_t k = 0; k < inputs.size(); ++k) CHECK(parallel[k] == serial[k]);
}

TEST_CASE("resample rejects too few frames, bad F, non-finite values", "[resample][errors]") {
  const RowMatrix ok = knots(5, 2, [](double x, int) { return x; });
  CHECK_NOTHROW(resample_cycle(knots(2, 2, [](double x, int) { return x; }), 2));  // 3 rows: fine
  CHECK_THROWS_AS(resample_cycle(RowMatrix(2, 3), 10), DataError);
  CHECK_THROWS_AS(resample_cycle(RowMatrix(1, 3), 10), DataError);
  CHECK_THROWS_AS(resample_cycle(RowMatrix(0, 3), 10), DataError);
  CHECK_THROWS_AS(resample_cycle(ok, 1), DataError);
  CHECK_THROWS_AS(resample_cycle(ok, 0), DataError);
  CHECK_THROWS_AS(resample_cycle(ok, -4), DataError);
  CHECK_THROWS_WITH(resample_cycle(RowMatrix(2, 3), 10), Catch::Contains("at least 3"));
  CHECK_THROWS_WITH(resample_cycle(ok, 1), Catch::Contains("F must be >= 2"));
  RowMatrix bad = ok;
  bad(4, 1) = std::nan("");
  CHECK_THROWS_WITH(resample_cycle(bad, 10), Catch::Contains("frame 4") && Catch::Contains("column 1"));
  // No columns: an empty F x 0 result.
  const RowMatrix empty = resample_cycle(RowMatrix(4, 0), 6);
  CHECK(empty.rows() == 6);
  CHECK(empty.cols() == 0);
}

TEST_CASE("default F is the longest cycle's frame count", "[resample]") {
  CHECK(default_frames({120, 133, 97}) == 133);
  CHECK(default_frames({2}) == 2);
  CHECK_THROWS_AS(default_frames({}), DataError);
  CHECK_THROWS_AS(default_frames({1}), DataError);
  CHECK_THROWS_AS(default_frames({100, 0}), DataError);
  CHECK_THROWS_AS(default_frames({100, -5}), DataError);
}
