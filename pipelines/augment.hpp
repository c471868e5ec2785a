#pragma once
// A scale data set for benchmarks (`gaitflow augment`): a new store of N synthetic walking cycles
// made from the real ones of a store, with the layout ingest writes (/cycles, /postures), so
// sweeps and the all-pairs pass can be measured at N = 1,000-10,000.
//
// Synthetic cycle i is made from real cycle floor(i*M/N) (M real cycles, so every real cycle is
// used about N/M times and each subject keeps its share), keeping its subject label:
//  * tempo: the cycle's length n becomes n' = round(n * s), s uniform in [1 - tempo, 1 + tempo];
//  * a random smooth monotone time warp phi(u) = u + sum_{k=1..3} a_k sin(pi k u) / (pi k),
//    |a_k| <= warp / 3, so phi(0) = 0, phi(1) = 1 and phi' >= 1 - warp > 0 (warp < 1): posture
//    j = 0..n' of the new cycle (n' closes it) is the real cycle at frame phi(j/n') * n, by
//    Catmull-Rom interpolation of the frames, periodically extended past the ends;
//  * small posture noise, smooth and periodic over the cycle: per limb and axis o + h sin(2 pi u
//    + theta), o and h normal with standard deviation `noise`;
//  * every limb's vector renormalised, so postures stay 12 unit direction vectors.
// Each cycle's random numbers come from its own generator seeded by (seed, i): the result is
// deterministic for a seed and independent of the thread count.
#include <cstdint>
#include <map>
#include <string>

#include "engine/messages.hpp"

namespace gaitflow {

struct AugmentOptions {
  std::string store;       ///< input store (ingested)
  std::string out;         ///< output store (created; replaced if it is a gaitflow store)
  std::size_t cycles = 0;  ///< N >= 1
  std::uint64_t seed = 1;
  double warp = 0.2;    ///< time-warp strength, 0 <= warp < 1
  double tempo = 0.05;  ///< relative length change, 0 <= tempo < 0.5
  double noise = 0.01;  ///< posture noise (about radians), >= 0
  int threads = 0;
  void validate() const;  ///< throws UsageError
};

struct AugmentSummary {
  std::size_t cycles = 0, postures = 0, sources = 0;
  std::map<int, std::size_t> per_subject;
  double seconds = 0;
};

/// One synthetic cycle from a real one: `postures` holds frames a..b (the last row closes the
/// cycle), the result likewise (n' + 1 rows). `cycle_seed` seeds its random numbers.
RowMatrix augment_cycle(const RowMatrix& postures, std::uint64_t cycle_seed, double warp, double tempo, double noise);

/// Reads the training set of opt.store and writes opt.out atomically.
AugmentSummary run_augment(const AugmentOptions& opt);

}  // namespace gaitflow
