// Benchmark of the DSI kernels (SPEC §6) and the all-pairs flow graph (SPEC §7).
//
//   bench_dsi --F 200 --b 10 --D 25,50,100 --N 64 --threads 1,2
//
// For each D: N random smooth cycles; the all-pairs matrix with every thread count (best of
// --repeat runs), and on the same data the reference kernel over --ref-pairs pairs. One DP
// cell is one (p, d) entry including its cost: a pair has F (2D+1) cells.
// It also checks that every thread count gives the serial matrix bit for bit and that the
// fast and reference kernels agree on the sampled pairs.
#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"

using namespace gaitflow;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// N smooth periodic cycles (a few harmonics per dimension plus a little noise).
RowMatrix smooth_cycles(int N, int F, int b, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd;
  RowMatrix X = RowMatrix::Zero(N, static_cast<Eigen::Index>(F) * b);
  for (int n = 0; n < N; ++n)
    for (int k = 0; k < b; ++k) {
      for (int h = 1; h <= 3; ++h) {
        const double a = nd(rng) / h, ph = nd(rng);
        for (int p = 0; p < F; ++p) X(n, p * b + k) += a * std::sin(2.0 * M_PI * h * p / F + ph);
      }
      for (int p = 0; p < F; ++p) X(n, p * b + k) += 0.05 * nd(rng);
    }
  return X;
}

/// Best-of-`repeat` wall time of f().
template <class Fn>
double best_time(int repeat, Fn&& f) {
  double best = 1e300;
  for (int r = 0; r < repeat; ++r) {
    const auto t0 = Clock::now();
    f();
    best = std::min(best, seconds_since(t0));
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"DSI kernel and all-pairs benchmark"};
  int F = 200, b = 10, N = 64, repeat = 3, ref_pairs = 256;
  std::vector<int> Ds{25, 50, 100}, threads{1, 2};
  double mu = 0.01;
  std::string boundary = "cyclic";
  std::uint64_t seed = 1;
  app.add_option("--F", F, "frames per cycle")->capture_default_str();
  app.add_option("--b", b, "dimensions per sample")->capture_default_str();
  app.add_option("--D", Ds, "disparity ranges, comma separated")->delimiter(',')->capture_default_str();
  app.add_option("--N", N, "cycles (N(N-1) ordered pairs)")->capture_default_str();
  app.add_option("--threads", threads, "thread counts, comma separated")->delimiter(',')->capture_default_str();
  app.add_option("--mu", mu, "disparity-change penalty")->capture_default_str();
  app.add_option("--boundary", boundary, "cyclic or clamp")->capture_default_str();
  app.add_option("--repeat", repeat, "runs per measurement (best is reported)")->capture_default_str();
  app.add_option("--ref-pairs", ref_pairs, "pairs timed with the reference kernel")->capture_default_str();
  app.add_option("--seed", seed, "data seed")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const Boundary bd = parse_boundary(boundary);
  const RowMatrix X = smooth_cycles(N, F, b, seed);
  const std::size_t pairs = static_cast<std::size_t>(N) * static_cast<std::size_t>(N - 1);
#if defined(__AVX512F__)
  const char* kernel = "AVX-512 intrinsics";
#else
  const char* kernel = "generic (compiler-vectorised)";
#endif
  std::printf("DSI bench: F=%d b=%d N=%d (%zu ordered pairs) mu=%g boundary=%s, fast kernel: %s\n",
              F, b, N, pairs, mu, boundary_name(bd), kernel);
  std::printf("cells/pair = F(2D+1); best of %d runs; reference timed on %d pairs\n\n", repeat,
              ref_pairs);
  std::printf("%5s %7s %7s %9s %12s %14s %8s | %12s %12s %9s\n", "D", "threads", "pairs",
              "seconds", "cells/s", "cells/s/core", "speedup", "serial c/s", "ref c/s",
              "fast/ref");

  bool all_ok = true;
  for (int D : Ds) {
    const DsiParams P{D, mu, bd};
    validate(P, F);
    const double cells_per_pair = static_cast<double>(F) * (2.0 * D + 1.0);

    // Serial fast kernel (no flow graph): the baseline matrix and the per-core kernel speed.
    RowMatrix serial;
    const double t_serial = best_time(repeat, [&] { serial = all_pairs_distance_serial(X, F, b, P); });
    const double serial_rate = cells_per_pair * static_cast<double>(pairs) / t_serial;

    // Reference kernel on the first ref_pairs ordered pairs, checked against the fast matrix.
    std::vector<std::pair<int, int>> sample;
    for (int m = 0; m < N && static_cast<int>(sample.size()) < ref_pairs; ++m)
      for (int n = 0; n < N && static_cast<int>(sample.size()) < ref_pairs; ++n)
        if (n != m) sample.emplace_back(n, m);
    double max_rel = 0.0;
    std::size_t mismatches = 0;
    const double t_ref = best_time(std::min(repeat, 2), [&] {
      for (auto [n, m] : sample) {
        const double r = dsi_distance_reference(X.row(n).data(), X.row(m).data(), F, b, P);
        if (r != serial(n, m)) ++mismatches;
        max_rel = std::max(max_rel, std::abs(r - serial(n, m)) / std::max(std::abs(r), 1e-300));
      }
    });
    const double ref_rate = cells_per_pair * static_cast<double>(sample.size()) / t_ref;

    double t_first = 0.0;
    for (std::size_t ti = 0; ti < threads.size(); ++ti) {
      const int t = threads[ti];
      RowMatrix out;
      const double secs = best_time(repeat, [&] { out = all_pairs_distance(X, F, b, P, t); });
      if (ti == 0) t_first = secs;
      const bool same = out.size() == serial.size() &&
                        std::memcmp(out.data(), serial.data(),
                                    sizeof(double) * static_cast<std::size_t>(out.size())) == 0;
      all_ok = all_ok && same;
      const double rate = cells_per_pair * static_cast<double>(pairs) / secs;
      std::printf("%5d %7d %7zu %9.4f %12.4g %14.4g %8.2f | %12.4g %12.4g %9.1f%s\n", D, t, pairs,
                  secs, rate, rate / t, t_first / secs, serial_rate, ref_rate,
                  serial_rate / ref_rate, same ? "" : "  MISMATCH vs serial");
    }
    if (mismatches != 0) {
      all_ok = false;
      std::printf("      reference differs on %zu of %zu pairs (max rel %.3g)\n", mismatches,
                  sample.size(), max_rel);
    }
  }
  std::printf("\nspeedup = time(first thread count) / time; serial c/s = fast kernel, plain loop, "
              "1 thread; fast/ref = serial c/s / ref c/s\n");
  std::printf("checks: every matrix bitwise equal to the serial one, reference equal on sampled "
              "pairs: %s\n", all_ok ? "ok" : "FAILED");
  return all_ok ? 0 : 1;
}
