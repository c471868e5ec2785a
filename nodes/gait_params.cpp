#include "nodes/gait_params.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>

#include "nodes/body_model.hpp"
#include "nodes/postures.hpp"

namespace gaitflow {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

Eigen::Vector3d horizontal(Eigen::Vector3d v) {
  v -= v.dot(kWorldUp) * kWorldUp;
  return v;
}

/// The first frame of `v` strictly inside (lo, hi), or -1.
std::int64_t first_inside(const std::vector<std::int64_t>& v, std::int64_t lo, std::int64_t hi) {
  for (std::int64_t f : v)
    if (f > lo && f < hi) return f;
  return -1;
}

}  // namespace

std::vector<Stride> compute_strides(const Joints& j, const RowMatrix& ht, const GaitEvents& ev) {
  std::vector<Stride> out;
  const double fps = j.fps;
  auto heel = [&](std::int64_t t, int s) {
    return Eigen::Vector3d(ht.row(static_cast<Eigen::Index>(t)).segment<3>(6 * s).transpose());
  };
  for (int s = 0; s < 2; ++s) {
    const int o = 1 - s;
    const auto& hs = ev.heel_strike[static_cast<std::size_t>(s)];
    for (std::size_t i = 0; i + 1 < hs.size(); ++i) {
      const std::int64_t a = hs[i], b = hs[i + 1];
      const double secs = static_cast<double>(b - a) / fps;
      const std::int64_t c = first_inside(ev.heel_strike[static_cast<std::size_t>(o)], a, b);
      if (secs < 0.6 || secs > 2.0 || c < 0) continue;  // not one stride (a pause, a missed event)
      Stride st;
      st.side = s;
      st.start = a;
      st.stop = b;
      std::vector<double>& v = st.values;
      v.assign(kGaitParameters.size(), kNaN);
      const Eigen::Vector3d stride = horizontal(heel(b, s) - heel(a, s));
      v[gp::StrideTime] = secs;
      v[gp::StrideLength] = stride.norm();
      v[gp::Cadence] = 120.0 / secs;
      v[gp::Speed] = horizontal(j.at(static_cast<int>(b), joint::Pelvis) - j.at(static_cast<int>(a), joint::Pelvis)).norm() / secs;
      v[gp::StepTime] = static_cast<double>(b - c) / fps;
      if (stride.norm() > 0) {
        const Eigen::Vector3d fwd = stride.normalized(), side = kWorldUp.cross(fwd);
        const Eigen::Vector3d step = horizontal(heel(b, s) - heel(b, o));
        v[gp::StepLength] = step.dot(fwd);
        v[gp::StepWidth] = std::abs(step.dot(side));
      }
      const std::int64_t to_own = first_inside(ev.toe_off[static_cast<std::size_t>(s)], a, b);
      const std::int64_t to_other = first_inside(ev.toe_off[static_cast<std::size_t>(o)], a, c);
      const double n = static_cast<double>(b - a);
      if (to_own >= 0) {
        v[gp::Stance] = 100.0 * static_cast<double>(to_own - a) / n;
        v[gp::Swing] = 100.0 - v[gp::Stance];
        if (to_other >= 0 && to_own > c)
          v[gp::DoubleSupport] = 100.0 * static_cast<double>((to_other - a) + (to_own - c)) / n;
      }
      out.push_back(std::move(st));
    }
  }
  std::stable_sort(out.begin(), out.end(), [](const Stride& x, const Stride& y) { return x.start < y.start; });
  return out;
}

GaitSummary summarize_strides(const std::vector<Stride>& strides) {
  GaitSummary g;
  g.strides = strides.size();
  for (std::size_t p = 0; p < kGaitParameters.size(); ++p) {
    double sum[3] = {0, 0, 0};
    int n[3] = {0, 0, 0};
    for (const Stride& s : strides) {
      const double x = s.values[p];
      if (!std::isfinite(x)) continue;
      sum[s.side] += x, ++n[s.side];
      sum[2] += x, ++n[2];
    }
    std::array<double, 5> row{};
    for (int k = 0; k < 3; ++k) row[static_cast<std::size_t>(k)] = n[k] ? sum[k] / n[k] : kNaN;
    double var = 0;
    for (const Stride& s : strides)
      if (std::isfinite(s.values[p])) var += (s.values[p] - row[2]) * (s.values[p] - row[2]);
    row[3] = n[2] ? std::sqrt(var / n[2]) : kNaN;
    const double L = row[0], R = row[1];
    row[4] = L + R != 0 ? 100.0 * (L - R) / (0.5 * (L + R)) : kNaN;
    g.values.push_back(row);
    const GaitParameter& gpar = kGaitParameters[p];
    if (std::isfinite(row[2]) && (row[2] < gpar.limit_low || row[2] > gpar.limit_high))
      g.flags.push_back(std::string(gpar.name) + "_outside_limits");
  }
  if (strides.empty()) g.flags.insert(g.flags.begin(), "no_strides");
  return g;
}

std::string joined_flags(const std::vector<std::string>& flags) {
  std::string s;
  for (const auto& f : flags) s += (s.empty() ? "" : ",") + f;
  return s;
}

}  // namespace gaitflow
