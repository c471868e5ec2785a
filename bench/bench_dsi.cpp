// Benchmark of the DSI kernels (method.md §6) and the all-pairs flow graph (method.md §7).
//
//   bench_dsi --F 200 --b 10 --D 25,50,100 --N 96 --threads 1,2 [--json FILE]
//
// For each D: N random smooth cycles; the all-pairs matrix with every thread count and both
// kernels (the pair kernel: both directions of a pair from one cost band; and the per-direction
// kernel; all_pairs_distance runs the pair kernel by default at b >= 4, or D <= 5, or b >= 2 with D <= 30:
// all_pairs_kernel), best of --repeat runs, interleaved; and on the same data
// the reference kernel over --ref-pairs pairs. One DP cell is one directed (p, d) entry
// including its cost: an ordered pair has F (2D+1) cells, for either kernel.
// It also checks that every thread count and both kernels give the serial matrix bit for bit,
// that the fast and reference kernels agree on the sampled pairs, and that float's pair kernel
// and the float all-pairs matrices (both kernels, every thread count) equal the float
// per-direction matrix bit for bit. --json FILE writes every figure
// (bench/bench_json.hpp: one results row per D, threads and kernel).
#include <CLI/CLI.hpp>
#if defined(__linux__)
#include <sched.h>
#endif
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_json.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"
#include "nodes/dsi_float.hpp"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

using namespace gaitflow;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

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

/// The serial fast kernel over every ordered pair with a given row-kernel variant.
double serial_kernel_rate(const RowMatrix& X, int F, int b, const DsiParams& P, bool generic, int repeat) {
  const int N = static_cast<int>(X.rows());
  DsiWorkspace ws;
  ws.generic_kernel = generic;
  double sink = 0.0;
  const double t = best_time(repeat, [&] {
    for (int m = 0; m < N; ++m) {
      ws.prepare_other(X.row(m).data(), F, b, P);
      for (int n = 0; n < N; ++n)
        if (n != m) sink += dsi_distance_prepared(X.row(n).data(), P, ws);
    }
  });
  if (sink < 0) std::printf("?");
  return static_cast<double>(F) * (2.0 * P.D + 1.0) * N * (N - 1) / t;
}

/// The serial pair kernel over every unordered pair (both directions each).
double serial_pair_rate(const RowMatrix& X, int F, int b, const DsiParams& P, int repeat) {
  const int N = static_cast<int>(X.rows());
  DsiWorkspace ws;
  double sink = 0.0;
  const double t = best_time(repeat, [&] {
    for (int m = 0; m < N; ++m) {
      ws.prepare_other(X.row(m).data(), F, b, P);
      for (int n = m + 1; n < N; ++n) {
        const DsiPairDistances d = dsi_distance_both_prepared(X.row(n).data(), X.row(m).data(), P, ws);
        sink += d.nm + d.mn;
      }
    }
  });
  if (sink < 0) std::printf("?");
  return static_cast<double>(F) * (2.0 * P.D + 1.0) * N * (N - 1) / t;
}

/// The serial single-precision pair kernel over every unordered pair; `same` tells whether its
/// matrix equals `per_direction` (the float per-direction kernel's) bit for bit.
double float_pair_rate(const RowMatrix& X, int F, int b, const DsiParams& P, int repeat, const RowMatrix& per_direction,
                       bool& same) {
  const int N = static_cast<int>(X.rows());
  DsiWorkspaceFloat ws;
  RowMatrix out = RowMatrix::Zero(N, N);
  const double t = best_time(repeat, [&] {
    for (int m = 0; m < N; ++m) {
      ws.prepare_other(X.row(m).data(), F, b, P);
      for (int n = m + 1; n < N; ++n) {
        const DsiPairDistances d = dsi_distance_float_both_prepared(X.row(n).data(), X.row(m).data(), P, ws);
        out(n, m) = d.nm;
        out(m, n) = d.mn;
      }
    }
  });
  same = std::memcmp(out.data(), per_direction.data(), sizeof(double) * static_cast<std::size_t>(out.size())) == 0;
  return static_cast<double>(F) * (2.0 * P.D + 1.0) * N * (N - 1) / t;
}

/// The serial single-precision kernel over every ordered pair; `worst` gets the largest
/// relative difference from the double matrix `dbl`.
double float_kernel_rate(const RowMatrix& X, int F, int b, const DsiParams& P, int repeat, const RowMatrix& dbl,
                         double& worst, RowMatrix& out) {
  const int N = static_cast<int>(X.rows());
  DsiWorkspaceFloat ws;
  out = RowMatrix::Zero(N, N);
  const double t = best_time(repeat, [&] {
    for (int m = 0; m < N; ++m) {
      ws.prepare_other(X.row(m).data(), F, b, P);
      for (int n = 0; n < N; ++n)
        if (n != m) out(n, m) = dsi_distance_float_prepared(X.row(n).data(), P, ws);
    }
  });
  worst = 0.0;
  for (int n = 0; n < N; ++n)
    for (int m = 0; m < N; ++m)
      if (n != m) worst = std::max(worst, std::abs(out(n, m) - dbl(n, m)) / dbl(n, m));
  return static_cast<double>(F) * (2.0 * P.D + 1.0) * N * (N - 1) / t;
}

#if defined(__AVX512F__)
/// What one core's vector FP pipes can do right now: 512-bit FMAs and subtractions in equal
/// numbers over 24 independent chains (enough to cover latency x pipes; Zen 5 runs two of each
/// per cycle, measured), best of a few 50 ms bursts, in vector ops per second. On a shared or
/// throttled machine this moves with the load, so the kernel's share of it is the more stable
/// figure.
double zmm_peak_rate() {
  double best = 0.0;
  for (int r = 0; r < 5; ++r) {
    __m512d a[12], s[12];
    for (int j = 0; j < 12; ++j) a[j] = s[j] = _mm512_set1_pd(1.0 + 1e-3 * j);
    __m512d m = _mm512_set1_pd(0.999999), c = _mm512_set1_pd(1e-9);
    asm volatile("" : "+v"(m), "+v"(c));  // keep the operands in registers, not memory
    const long n = 1000000;
    const auto t0 = Clock::now();
    for (long i = 0; i < n; ++i)
      for (int j = 0; j < 12; ++j) {
        a[j] = _mm512_fmadd_pd(a[j], m, c);
        s[j] = _mm512_sub_pd(s[j], c);
      }
    const double t = seconds_since(t0);
    double sum = 0.0;
    for (int j = 0; j < 12; ++j) sum += _mm512_reduce_add_pd(a[j]) + _mm512_reduce_add_pd(s[j]);
    if (sum == 0.0) std::printf("?");
    best = std::max(best, 24.0 * static_cast<double>(n) / t);
  }
  return best;
}
#endif

/// Vector FP-pipe operations per directed cell (see the comments at the use).
double ops_per_cell(bool pair, bool single, int b) {
  if (single) return pair ? (2.0 * b + 16.0) / 32.0 : (2.0 * b + 6.0) / 16.0;
  return pair ? (2.0 * b + 15.0) / 16.0 : (2.0 * b + 6.0) / 8.0;
}

const char* kernel_label(AllPairsKernel k) { return k == AllPairsKernel::Pair ? "pair" : "per-direction"; }

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"DSI kernel and all-pairs benchmark"};
  int F = 200, b = 10, N = 96, repeat = 5, ref_pairs = 256;
  std::vector<int> Ds{25, 50, 100}, threads{1, 2};
  double mu = 0.01;
  std::string boundary = "cyclic", json_path;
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
  app.add_option("--json", json_path, "also write every figure to this file as JSON");
  CLI11_PARSE(app, argc, argv);

  const Boundary bd = parse_boundary(boundary);
  const RowMatrix X = smooth_cycles(N, F, b, seed);
  const std::size_t pairs = static_cast<std::size_t>(N) * static_cast<std::size_t>(N - 1);
#if defined(__AVX512F__)
  const char* kernel = "AVX-512 intrinsics";
  const double peak = zmm_peak_rate();
#else
  const char* kernel = "generic (compiler-vectorised)";
  const double peak = 0.0;
#endif
  std::printf("DSI bench: F=%d b=%d N=%d (%zu ordered pairs) mu=%g boundary=%s, fast kernel: %s\n", F, b, N, pairs, mu,
              boundary_name(bd), kernel);
  std::printf("cells/pair = F(2D+1); best of %d runs; reference timed on %d pairs\n", repeat, ref_pairs);
  if (peak > 0)
    std::printf("core FP pipes: %.3g zmm ops/s (FMA + add mix); FP%% = a kernel's share of it per core\n", peak);
  std::printf("\n%5s %7s %20s %9s %12s %14s %8s %8s %5s\n", "D", "threads", "kernel", "seconds", "cells/s",
              "cells/s/core", "speedup", "new/old", "FP%");

  std::vector<bench::JsonRow> rows;
  std::string failures;
  const auto fail = [&](const std::string& what) { failures += (failures.empty() ? "" : "; ") + what; };
  const AllPairsKernel kernels[2] = {AllPairsKernel::PerDirection, AllPairsKernel::Pair};
  const auto fp_share = [&](double rate_per_core, bool pair, bool single) {
    return peak > 0 ? rate_per_core * ops_per_cell(pair, single, b) / peak : 0.0;
  };
  for (int D : Ds) {
    const DsiParams P{D, mu, bd};
    validate(P, F);
    const double cells_per_pair = static_cast<double>(F) * (2.0 * D + 1.0);

    // Reference kernel on the first ref_pairs ordered pairs, checked against the fast matrix.
    std::vector<std::pair<int, int>> sample;
    for (int m = 0; m < N && static_cast<int>(sample.size()) < ref_pairs; ++m)
      for (int n = 0; n < N && static_cast<int>(sample.size()) < ref_pairs; ++n)
        if (n != m) sample.emplace_back(n, m);

    // Serial per-direction kernel (no flow graph: the baseline matrix), the reference kernel,
    // and the flow graph at each thread count with both kernels in both precisions (run k:
    // kernel k & 1, float when k >= 2), interleaved within every repetition so that a slow
    // spell of this shared machine hits them all alike; best of `repeat` for each. The float
    // matrices must all equal the first one (and, below, the serial float kernel's).
    RowMatrix serial, float_graph;
    DsiParams Pf = P;
    Pf.precision = Precision::Float;
    double t_serial = 1e300, t_ref = 1e300;
    constexpr int kRuns = 4;
    std::vector<std::array<double, kRuns>> t_threads(threads.size(), {1e300, 1e300, 1e300, 1e300});
    std::vector<std::array<bool, kRuns>> same(threads.size(), {true, true, true, true});
    double max_rel = 0.0;
    std::size_t mismatches = 0;
    for (int r = 0; r < repeat; ++r) {
      auto t0 = Clock::now();
      serial = all_pairs_distance_serial(X, F, b, P);
      t_serial = std::min(t_serial, seconds_since(t0));
      t0 = Clock::now();
      for (auto [n, m] : sample) {
        const double ref = dsi_distance_reference(X.row(n).data(), X.row(m).data(), F, b, P);
        if (r > 0) continue;  // checked once
        if (ref != serial(n, m)) ++mismatches;
        max_rel = std::max(max_rel, std::abs(ref - serial(n, m)) / std::max(std::abs(ref), 1e-300));
      }
      t_ref = std::min(t_ref, seconds_since(t0));
      for (std::size_t ti = 0; ti < threads.size(); ++ti)
        for (int k = 0; k < kRuns; ++k) {
          t0 = Clock::now();
          const RowMatrix out = all_pairs_distance(X, F, b, k >= 2 ? Pf : P, threads[ti], {}, {}, kernels[k & 1]);
          t_threads[ti][k] = std::min(t_threads[ti][k], seconds_since(t0));
          if (k >= 2 && float_graph.size() == 0) float_graph = out;
          const RowMatrix& want = k >= 2 ? float_graph : serial;
          same[ti][k] = same[ti][k] && out.size() == want.size() &&
                        std::memcmp(out.data(), want.data(), sizeof(double) * static_cast<std::size_t>(out.size())) ==
                            0;
        }
    }
    const double ref_rate = cells_per_pair * static_cast<double>(sample.size()) / t_ref;
    for (std::size_t ti = 0; ti < threads.size(); ++ti)
      for (int k = 0; k < kRuns; ++k) {
        const bool single = k >= 2, pair = (k & 1) != 0;
        const std::string label = std::string(kernel_label(kernels[k & 1])) + (single ? " float" : "");
        if (!same[ti][k])
          fail(label + " matrix at D=" + std::to_string(D) + " threads=" + std::to_string(threads[ti]) +
               " differs from the serial one");
        const double rate = cells_per_pair * static_cast<double>(pairs) / t_threads[ti][k];
        const double per_core = rate / threads[ti], speedup = t_threads[0][k] / t_threads[ti][k];
        const double vs_old = t_threads[ti][k & 2] / t_threads[ti][k];  // per-direction, same precision
        const double share = fp_share(per_core, pair, single);
        std::printf("%5d %7d %20s %9.4f %12.4g %14.4g %8.2f %8.2f %4.0f%%%s\n", D, threads[ti], label.c_str(),
                    t_threads[ti][k], rate, per_core, speedup, vs_old, 100.0 * share,
                    same[ti][k] ? "" : "  MISMATCH vs serial");
        rows.push_back(bench::JsonRow()
                           .set("D", D)
                           .set("threads", threads[ti])
                           .set("kernel", kernel_label(kernels[k & 1]))
                           .set("precision", single ? "float" : "double")
                           .set("graph", "all_pairs_distance")
                           .set("seconds", t_threads[ti][k])
                           .set("cells_per_s", rate)
                           .set("cells_per_s_per_core", per_core)
                           .set("speedup", speedup)
                           .set("ratio_vs_per_direction", vs_old)
                           .set("fp_pipe_share", share));
      }
    // Serial kernels, 1 thread, no graph.
    const double generic_rate = serial_kernel_rate(X, F, b, P, true, repeat);
    const double old_rate = serial_kernel_rate(X, F, b, P, false, repeat);
    const double pair_rate = serial_pair_rate(X, F, b, P, repeat);
    double float_err = 0.0;
    RowMatrix float_matrix;
    const double float_rate = float_kernel_rate(X, F, b, P, repeat, serial, float_err, float_matrix);
    bool float_same = false;
    const double float_pair = float_pair_rate(X, F, b, P, repeat, float_matrix, float_same);
    if (!float_same) fail("float pair matrix at D=" + std::to_string(D) + " differs from the float per-direction one");
    if (std::memcmp(float_graph.data(), float_matrix.data(), sizeof(double) * static_cast<std::size_t>(N) * N) != 0)
      fail("float all-pairs matrix at D=" + std::to_string(D) + " differs from the serial float kernel's");
    std::printf(
        "      serial kernels (1 thread, no graph), cells/s: pair %.4g (FP %.0f%%), per-direction %.4g (FP %.0f%%), "
        "pair/per-direction %.2fx; generic row kernel %.4g, reference %.4g\n",
        pair_rate, 100.0 * fp_share(pair_rate, true, false), old_rate, 100.0 * fp_share(old_rate, false, false),
        pair_rate / old_rate, generic_rate, ref_rate);
    std::printf(
        "      --precision float: pair %.4g, per-direction %.4g cells/s (%.2fx); pair %.2fx the double pair kernel; "
        "largest relative error vs double %.3g%s\n",
        float_pair, float_rate, float_pair / float_rate, float_pair / pair_rate, float_err,
        float_same ? "" : "  FLOAT PAIR MISMATCH");
    struct Serial {
      const char* kernel;
      const char* precision;
      double rate;
      bool pair, single;
    };
    for (const Serial& sr : {Serial{"pair", "double", pair_rate, true, false},
                             Serial{"per-direction", "double", old_rate, false, false},
                             Serial{"generic per-direction", "double", generic_rate, false, false},
                             Serial{"reference", "double", ref_rate, false, false},
                             Serial{"pair", "float", float_pair, true, true},
                             Serial{"per-direction", "float", float_rate, false, true}}) {
      const bool fast = std::string(sr.kernel) == "pair" || std::string(sr.kernel) == "per-direction";
      bench::JsonRow row;
      row.set("D", D)
          .set("threads", 1)
          .set("kernel", sr.kernel)
          .set("precision", sr.precision)
          .set("graph", "serial loop")
          .set("cells_per_s", sr.rate)
          .set("cells_per_s_per_core", sr.rate)
          .set("speedup", 1.0)
          .set("ratio_vs_per_direction", sr.rate / (sr.single ? float_rate : old_rate))
          .set("fp_pipe_share", fast ? fp_share(sr.rate, sr.pair, sr.single) : 0.0);
      if (sr.single) row.set("max_rel_error_vs_double", float_err);
      rows.push_back(row);
    }
    if (mismatches != 0) {
      fail("reference differs on " + std::to_string(mismatches) + " sampled pairs at D=" + std::to_string(D));
      std::printf("      reference differs on %zu of %zu pairs (max rel %.3g)\n", mismatches, sample.size(), max_rel);
    }
  }
#if defined(__linux__)
  // On a VM whose vCPUs share host cores with other tenants one vCPU can be much slower than
  // another for minutes at a time, which makes a one-thread figure (and the speed-up against
  // it) depend on where the thread ran. Show it: the serial kernels pinned to each CPU in turn.
  {
    cpu_set_t allowed;
    if (sched_getaffinity(0, sizeof(allowed), &allowed) == 0 && CPU_COUNT(&allowed) > 1) {
      const DsiParams P{Ds.back(), mu, bd};
      std::printf("\nserial kernels pinned to each CPU (D = %d), cells/s:", P.D);
      for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
        if (!CPU_ISSET(cpu, &allowed)) continue;
        cpu_set_t one;
        CPU_ZERO(&one);
        CPU_SET(cpu, &one);
        if (sched_setaffinity(0, sizeof(one), &one) != 0) continue;
        const int rep = std::max(1, repeat / 2);
        std::printf(" cpu%d pair %.3g per-direction %.3g;", cpu, serial_pair_rate(X, F, b, P, rep),
                    serial_kernel_rate(X, F, b, P, false, rep));
      }
      sched_setaffinity(0, sizeof(allowed), &allowed);
      std::printf("\n");
    }
  }
#endif
  std::printf(
      "\nspeedup = time(first thread count) / time, same kernel; new/old = per-direction time / this kernel's "
      "time, same thread count and precision\n");
  // Vector FP-pipe ops per directed cell: per-direction 2b + 6 per 8 cells (b subtractions,
  // some as fnmadd, b FMAs, 2 min, 2 add, 2 valignq); pair 2b + 15 per 16 cells (one cost for
  // two cells, 6 DP ops for each direction, the 8 x 8 transpose's 24 shuffles per 64 costs);
  // float: the same per 16 / 32 cells, the 16 x 16 transpose 64 shuffles per 256 costs. Lanes
  // just outside a row's band add a few percent more.
  std::printf("checks: every matrix bitwise equal to the serial one, reference equal on sampled pairs: %s\n",
              failures.empty() ? "ok" : ("FAILED: " + failures).c_str());
  if (!json_path.empty()) {
    bench::JsonRow params;
    std::string Dlist, tlist;
    for (int D : Ds) Dlist += (Dlist.empty() ? "" : ",") + std::to_string(D);
    for (int t : threads) tlist += (tlist.empty() ? "" : ",") + std::to_string(t);
    params.set("F", F).set("b", b).set("D", Dlist).set("N", N).set("threads", tlist).set("mu", mu);
    params.set("boundary", boundary_name(bd)).set("repeat", repeat).set("ref_pairs", ref_pairs);
    params.set("seed", static_cast<long long>(seed)).set("fast_kernel", kernel).set("fp_peak_zmm_ops_per_s", peak);
    if (!bench::write_bench_json(json_path, "bench_dsi", GAITFLOW_SOURCE_DIR, params, rows,
                                 failures.empty() ? "ok" : failures)) {
      std::fprintf(stderr, "bench_dsi: cannot write %s\n", json_path.c_str());
      return 1;
    }
  }
  return failures.empty() ? 0 : 1;
}
