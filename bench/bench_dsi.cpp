// Benchmark of the DSI kernels (method.md §6) and the all-pairs flow graph (method.md §7).
//
//   bench_dsi --F 200 --b 10 --D 25,50,100 --N 96 --threads 1,2
//
// For each D: N random smooth cycles; the all-pairs matrix with every thread count (best of
// --repeat runs), and on the same data the reference kernel over --ref-pairs pairs. One DP
// cell is one (p, d) entry including its cost: a pair has F (2D+1) cells.
// It also checks that every thread count gives the serial matrix bit for bit and that the
// fast and reference kernels agree on the sampled pairs.
#include <CLI/CLI.hpp>
#if defined(__linux__)
#include <sched.h>
#endif
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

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

/// The serial single-precision kernel over every ordered pair; `worst` gets the largest
/// relative difference from the double matrix `dbl`.
double float_kernel_rate(const RowMatrix& X, int F, int b, const DsiParams& P, int repeat, const RowMatrix& dbl,
                         double& worst) {
  const int N = static_cast<int>(X.rows());
  DsiWorkspaceFloat ws;
  RowMatrix out = RowMatrix::Zero(N, N);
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

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"DSI kernel and all-pairs benchmark"};
  int F = 200, b = 10, N = 96, repeat = 5, ref_pairs = 256;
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
  std::printf("DSI bench: F=%d b=%d N=%d (%zu ordered pairs) mu=%g boundary=%s, fast kernel: %s\n", F, b, N, pairs, mu,
              boundary_name(bd), kernel);
  std::printf("cells/pair = F(2D+1); best of %d runs; reference timed on %d pairs\n\n", repeat, ref_pairs);
  std::printf("%5s %7s %7s %9s %12s %14s %8s | %12s %12s %9s\n", "D", "threads", "pairs", "seconds", "cells/s",
              "cells/s/core", "speedup", "serial c/s", "ref c/s", "fast/ref");

  bool all_ok = true;
  for (int D : Ds) {
    const DsiParams P{D, mu, bd};
    validate(P, F);
    const double cells_per_pair = static_cast<double>(F) * (2.0 * D + 1.0);

    // Reference kernel on the first ref_pairs ordered pairs, checked against the fast matrix.
    std::vector<std::pair<int, int>> sample;
    for (int m = 0; m < N && static_cast<int>(sample.size()) < ref_pairs; ++m)
      for (int n = 0; n < N && static_cast<int>(sample.size()) < ref_pairs; ++n)
        if (n != m) sample.emplace_back(n, m);

    // Serial fast kernel (no flow graph: the baseline matrix and the per-core kernel speed),
    // the reference kernel, and the flow graph at each thread count, interleaved within every
    // repetition so that a slow spell of this shared machine hits them all alike; best of
    // `repeat` for each.
    RowMatrix serial;
    double t_serial = 1e300, t_ref = 1e300;
    std::vector<double> t_threads(threads.size(), 1e300);
    std::vector<bool> same(threads.size(), true);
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
      for (std::size_t ti = 0; ti < threads.size(); ++ti) {
        t0 = Clock::now();
        const RowMatrix out = all_pairs_distance(X, F, b, P, threads[ti]);
        t_threads[ti] = std::min(t_threads[ti], seconds_since(t0));
        same[ti] = same[ti] && out.size() == serial.size() &&
                   std::memcmp(out.data(), serial.data(), sizeof(double) * static_cast<std::size_t>(out.size())) == 0;
      }
    }
    const double serial_rate = cells_per_pair * static_cast<double>(pairs) / t_serial;
    const double ref_rate = cells_per_pair * static_cast<double>(sample.size()) / t_ref;
    for (std::size_t ti = 0; ti < threads.size(); ++ti) {
      all_ok = all_ok && same[ti];
      const double rate = cells_per_pair * static_cast<double>(pairs) / t_threads[ti];
      std::printf("%5d %7d %7zu %9.4f %12.4g %14.4g %8.2f | %12.4g %12.4g %9.1f%s\n", D, threads[ti], pairs,
                  t_threads[ti], rate, rate / threads[ti], t_threads[0] / t_threads[ti], serial_rate, ref_rate,
                  serial_rate / ref_rate, same[ti] ? "" : "  MISMATCH vs serial");
    }
    const double generic_rate = serial_kernel_rate(X, F, b, P, true, repeat);
    const double best_rate = serial_kernel_rate(X, F, b, P, false, repeat);
    double float_err = 0.0;
    const double float_rate = float_kernel_rate(X, F, b, P, repeat, serial, float_err);
    std::printf(
        "      serial kernels (1 thread, no graph): fast %.4g, generic row kernel %.4g, "
        "reference %.4g cells/s\n",
        best_rate, generic_rate, ref_rate);
    std::printf("      --precision float: %.4g cells/s, %.2fx the double kernel; largest relative error %.3g\n",
                float_rate, float_rate / best_rate, float_err);
#if defined(__AVX512F__)
    // 2b + 6 vector FP-pipe ops per 8 cells: b subtractions (some as fnmadd), b FMAs, 2 mins,
    // 2 adds, 2 valignq (the lanes just outside a row's band add a few percent more).
    const double peak = zmm_peak_rate();
    std::printf(
        "      core FP pipes now: %.3g zmm ops/s (FMA + add mix); the fast kernel's %d ops per "
        "8 cells use %.0f%% of it\n",
        peak, 2 * b + 6, 100.0 * best_rate * (2.0 * b + 6.0) / 8.0 / peak);
#endif
    if (mismatches != 0) {
      all_ok = false;
      std::printf("      reference differs on %zu of %zu pairs (max rel %.3g)\n", mismatches, sample.size(), max_rel);
    }
  }
#if defined(__linux__)
  // On a VM whose vCPUs share host cores with other tenants one vCPU can be much slower than
  // another for minutes at a time, which makes a one-thread figure (and the speed-up against
  // it) depend on where the thread ran. Show it: the serial kernel pinned to each CPU in turn.
  {
    cpu_set_t allowed;
    if (sched_getaffinity(0, sizeof(allowed), &allowed) == 0 && CPU_COUNT(&allowed) > 1) {
      const DsiParams P{Ds.back(), mu, bd};
      std::printf("\nserial fast kernel pinned to each CPU (D = %d):", P.D);
      for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
        if (!CPU_ISSET(cpu, &allowed)) continue;
        cpu_set_t one;
        CPU_ZERO(&one);
        CPU_SET(cpu, &one);
        if (sched_setaffinity(0, sizeof(one), &one) != 0) continue;
        std::printf(" cpu%d %.3g", cpu, serial_kernel_rate(X, F, b, P, false, std::max(1, repeat / 2)));
      }
      sched_setaffinity(0, sizeof(allowed), &allowed);
      std::printf(" cells/s\n");
    }
  }
#endif
  std::printf(
      "\nspeedup = time(first thread count) / time; serial c/s = fast kernel, plain loop, "
      "1 thread; fast/ref = serial c/s / ref c/s\n");
  std::printf(
      "checks: every matrix bitwise equal to the serial one, reference equal on sampled "
      "pairs: %s\n",
      all_ok ? "ok" : "FAILED");
  return all_ok ? 0 : 1;
}
