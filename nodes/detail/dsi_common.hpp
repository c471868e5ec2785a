#pragma once
// Internal to nodes/dsi.cpp and nodes/dsi_float.cpp (not installed): what the double and the
// float kernel share: the cost step of a cell and the layout of the other cycle x_m that the fast
// row kernels read.
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "nodes/dsi.hpp"

namespace gaitflow::detail {

/// e + t², the one cost step of every kernel, double or float: one rounding (a fused
/// multiply-add) where the target has FMA, else t * t + e.
template <class T>
inline T sq_acc(T t, T e) {
#if defined(__FMA__) || defined(__ARM_FEATURE_FMA)
  return std::fma(t, t, e);
#else
  return t * t + e;
#endif
}

/// Lays x_m (F x b doubles, row-major) out in `xmt` as T: b rows (one per dimension) of `ld`
/// columns; column j < F + 2D holds sample dsi_column_sample(j, D, F, boundary), +inf where that
/// is outside the cycle (Clamp), and the slack columns after them hold 0 (the kernels read them
/// only for lanes that are never used). ld is F + 2D plus W columns of slack (a vector of W
/// lanes may reach W - 1 past the band), rounded up to a multiple of W, so every row of `xmt`
/// starts as aligned as its first. Returns ld.
template <int W, class T, class Alloc>
std::ptrdiff_t layout_other(std::vector<T, Alloc>& xmt, const double* xm, int F, int b, int D, Boundary boundary) {
  const std::ptrdiff_t L = F + 2 * D;
  const std::ptrdiff_t ld = (L + W + W - 1) / W * W;
  xmt.assign(static_cast<std::size_t>(b) * static_cast<std::size_t>(ld), T(0));
  for (std::ptrdiff_t j = 0; j < L; ++j) {
    const int q = dsi_column_sample(j, D, F, boundary);
    for (int k = 0; k < b; ++k)
      xmt[static_cast<std::size_t>(k * ld + j)] =
          q < 0 ? std::numeric_limits<T>::infinity() : static_cast<T>(xm[static_cast<std::ptrdiff_t>(q) * b + k]);
  }
  return ld;
}

}  // namespace gaitflow::detail
