#pragma once
// N random cycles (standard normal values), one row of F x b values per cycle: the synthetic
// input of the all-pairs and median tests.
#include <cstdint>
#include <random>

#include "engine/messages.hpp"

namespace gaitflow::test {

inline RowMatrix random_cycles(int N, int F, int b, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd;
  RowMatrix X(N, static_cast<Eigen::Index>(F) * b);
  for (Eigen::Index i = 0; i < X.size(); ++i) X.data()[i] = nd(rng);
  return X;
}

}  // namespace gaitflow::test
