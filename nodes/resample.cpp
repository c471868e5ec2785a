// method.md §5: cubic-spline resampling of a cycle to F frames at uniform phase.
//
// Why GSL: its spline code is a well-kept, widely used implementation; there is no point in
// writing and testing our own tridiagonal solver.
//
// Why a *natural* spline (gsl_interp_cspline) and not a periodic one (gsl_interp_cspline_periodic):
// the closing frame b is a real, measured frame of the next period, not an exact copy of frame a.
// A periodic spline requires y(b) == y(a) (GSL documents a discontinuity at the boundary
// otherwise), i.e. one of the two frames would have to be overwritten with a forced value,
// distorting the end of the cycle. The natural spline goes
// through every measured frame; its only cost is the end condition S'' = 0 at a and b, which
// perturbs the curve in the first and last knot intervals only (the effect decays by a factor
// of about 2 − √3 ≈ 0.27 per knot towards the interior). See tests/test_resample.cpp for
// measured errors.
#include "nodes/resample.hpp"

#include "nodes/pca.hpp"

#include <gsl/gsl_errno.h>
#include <gsl/gsl_spline.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <new>
#include <string>

#include "engine/errors.hpp"

namespace gaitflow {

namespace {

/// GSL's default error handler aborts the process. Turn it off once, process-wide, before the
/// first GSL call (function-local static: thread-safe initialisation); every return code is
/// checked instead.
void gsl_errors_off() {
  [[maybe_unused]] static const bool once = [] {
    gsl_set_error_handler_off();
    return true;
  }();
}

struct SplineFree {
  void operator()(gsl_spline* s) const noexcept { gsl_spline_free(s); }
};
struct AccelFree {
  void operator()(gsl_interp_accel* a) const noexcept { gsl_interp_accel_free(a); }
};

}  // namespace

RowMatrix resample_cycle(const RowMatrix& Y, int F) {
  const Eigen::Index knots = Y.rows();
  if (knots < 3)
    throw DataError(
        "resample: a cycle needs at least 3 frames a..b (2 frames plus the closing "
        "frame) for a cubic spline, got " +
        std::to_string(knots));
  if (F < 2) throw DataError("resample: F must be >= 2 frames, got " + std::to_string(F));
  if (!Y.allFinite()) {
    for (Eigen::Index r = 0; r < Y.rows(); ++r)
      for (Eigen::Index c = 0; c < Y.cols(); ++c)
        if (!std::isfinite(Y(r, c)))
          throw DataError("resample: non-finite value in cycle frame " + std::to_string(r) + ", column " +
                          std::to_string(c));
  }

  // Knots x = 0..n (frames from a); samples x_p = p·n/F, all in [0, n).
  const double n = static_cast<double>(knots - 1);
  std::vector<double> x(static_cast<std::size_t>(knots));
  for (Eigen::Index i = 0; i < knots; ++i) x[static_cast<std::size_t>(i)] = static_cast<double>(i);  // exact integers
  std::vector<double> xs(static_cast<std::size_t>(F));
  for (int p = 0; p < F; ++p) xs[static_cast<std::size_t>(p)] = static_cast<double>(p) * n / static_cast<double>(F);
  return natural_spline(x, Y, xs);
}

RowMatrix natural_spline(const std::vector<double>& x, const RowMatrix& Y, const std::vector<double>& xs) {
  const std::size_t size = x.size();
  if (size < 3) throw DataError("spline: needs at least 3 knots, got " + std::to_string(size));
  if (static_cast<std::size_t>(Y.rows()) != size)
    throw DataError("spline: " + std::to_string(size) + " knots but " + std::to_string(Y.rows()) + " rows of values");
  for (std::size_t i = 0; i + 1 < size; ++i)
    if (!(x[i] < x[i + 1])) throw DataError("spline: knots must increase strictly");
  for (double v : xs)
    if (!(v >= x.front() && v <= x.back()))
      throw DataError("spline: x = " + std::to_string(v) + " is outside the knots");

  const Eigen::Index cols = Y.cols();
  RowMatrix out(static_cast<Eigen::Index>(xs.size()), cols);
  if (cols == 0) return out;

  gsl_errors_off();
  std::unique_ptr<gsl_spline, SplineFree> spline(gsl_spline_alloc(gsl_interp_cspline, size));
  std::unique_ptr<gsl_interp_accel, AccelFree> accel(gsl_interp_accel_alloc());
  if (!spline || !accel) throw std::bad_alloc();

  Eigen::VectorXd y(static_cast<Eigen::Index>(size));  // one column, contiguous (Y is row-major)
  for (Eigen::Index c = 0; c < cols; ++c) {
    y = Y.col(c);
    if (int rc = gsl_spline_init(spline.get(), x.data(), y.data(), size); rc != GSL_SUCCESS)
      throw DataError(std::string("resample: gsl_spline_init failed: ") + gsl_strerror(rc));
    gsl_interp_accel_reset(accel.get());  // restart the interval search per column
    for (std::size_t p = 0; p < xs.size(); ++p) {
      double v = 0.0;
      if (int rc = gsl_spline_eval_e(spline.get(), xs[p], accel.get(), &v); rc != GSL_SUCCESS)
        throw DataError(std::string("resample: gsl_spline_eval failed at x = ") + std::to_string(xs[p]) + ": " +
                        gsl_strerror(rc));
      out(static_cast<Eigen::Index>(p), c) = v;
    }
  }
  return out;
}

int default_frames(const std::vector<int>& cycle_lengths) {
  if (cycle_lengths.empty()) throw DataError("resample: no cycles to take the default F from");
  for (std::size_t i = 0; i < cycle_lengths.size(); ++i)
    if (cycle_lengths[i] < 1)
      throw DataError("resample: cycle " + std::to_string(i) + " has " + std::to_string(cycle_lengths[i]) + " frames");
  const int F = *std::max_element(cycle_lengths.begin(), cycle_lengths.end());
  if (F < 2) throw DataError("resample: the longest cycle has " + std::to_string(F) + " frame(s); F must be >= 2");
  return F;
}

RowMatrix project_and_resample(const Pca& pca, const RowMatrix& postures, int b, int F) {
  return resample_cycle(pca.project(postures, b), F);
}

}  // namespace gaitflow
