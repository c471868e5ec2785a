#include "nodes/cycles.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <string>
#include <string_view>

#include "engine/errors.hpp"
#include "nodes/body_model.hpp"
#include "nodes/postures.hpp"

namespace gaitflow {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool frame_finite(const Joints& j, int t) { return j.xyz.row(t).allFinite(); }

/// `seconds` x `fps` as a whole number of frames in [lo, hi], computed in double so that no
/// product overflows an int whatever the values (NaN gives lo).
int frames_of(double seconds, double fps, int lo, int hi) {
  const double f = std::round(seconds * fps);
  if (!(f >= lo)) return lo;
  return f >= hi ? hi : static_cast<int>(f);
}

/// Gaussian smoothing that ignores NaN samples (renormalises over the finite ones).
std::vector<double> smooth(const std::vector<double>& x, double sigma) {
  if (!(sigma > 0)) return x;
  const int n = static_cast<int>(x.size());
  // A window wider than the signal adds nothing: cap it there (no overflow, bounded work).
  const double h = std::ceil(3 * sigma);
  const int half = h < n ? static_cast<int>(h) : std::max(n, 1);
  std::vector<double> w(2 * half + 1);
  for (int k = -half; k <= half; ++k) w[k + half] = std::exp(-0.5 * k * k / (sigma * sigma));
  std::vector<double> y(x.size(), kNaN);
  for (int t = 0; t < n; ++t) {
    if (!std::isfinite(x[t])) continue;
    double s = 0, ws = 0;
    for (int k = -half; k <= half; ++k) {
      const int u = t + k;
      if (u < 0 || u >= n || !std::isfinite(x[u])) continue;
      s += w[k + half] * x[u];
      ws += w[k + half];
    }
    y[t] = s / ws;
  }
  return y;
}

double median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

/// Horizontal direction of travel around frame t (pelvis displacement over ±half frames).
Eigen::Vector3d travel_direction(const Joints& j, int t, int half) {
  const int a = std::max(0, t - half), b = std::min(j.frames() - 1, t + half);
  Eigen::Vector3d d = j.at(b, joint::Pelvis) - j.at(a, joint::Pelvis);
  d -= d.dot(kWorldUp) * kWorldUp;
  const double n = d.norm();
  return n > 0 ? Eigen::Vector3d(d / n) : Eigen::Vector3d::Zero();
}

/// A value for a message: whole numbers up to 1e7, else 3 significant digits.
std::string shown(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, std::fabs(v) < 1e7 ? "%.0f" : "%.3g", v);
  return buf;
}
std::string shown_m(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, std::fabs(v) < 1e3 ? "%.3f" : "%.3g", v);
  return buf;
}
/// A joint's or limb's name in quotes.
std::string quoted(std::string_view name) {
  std::string q;  // appended piecewise (GCC 12 warns falsely on "'" + std::string(...))
  q.push_back('\'');
  q.append(name);
  q.push_back('\'');
  return q;
}
std::string joint_name(int k) { return quoted(kJointNames[static_cast<std::size_t>(k)]); }

/// Why frames [a, b] of a cycle cannot be a body's motion, or "" (finite values assumed). The
/// bounds also keep huge finite values (1e300 in a file) out of later arithmetic, where they
/// would overflow to inf/NaN or lose every digit of the motion.
std::string implausible_motion(const Joints& j, int a, int b, double fps, const CycleOptions& opt) {
  for (int t = a; t < b; ++t)
    for (int k = 0; k < kJoints; ++k) {
      const double v = (j.at(t + 1, k) - j.at(t, k)).norm() * fps;  // inf when it overflows
      if (!(v <= opt.max_joint_speed_mps))
        return "implausible joint speed (joint " + joint_name(k) + " moves " + shown(v) + " m/s at frame " +
               std::to_string(t + 1) + ")";
    }
  // Far from the origin without a jump: the motion is lost in rounding (x + 1e300 == 1e300).
  for (int t = a; t <= b; ++t)
    for (int k = 0; k < kJoints; ++k) {
      const double r = j.at(t, k).cwiseAbs().maxCoeff();
      if (!(r <= opt.max_position_m))
        return "implausible position (joint " + joint_name(k) + " has a coordinate of " + shown_m(r) + " m at frame " +
               std::to_string(t) + ")";
    }
  std::vector<double> len(static_cast<std::size_t>(b - a + 1));
  for (const Limb& l : kLimbTable) {
    for (int t = a; t <= b; ++t) len[static_cast<std::size_t>(t - a)] = (j.at(t, l.child) - j.at(t, l.parent)).norm();
    const double m = median(len);
    for (int t = a; t <= b; ++t) {
      const double x = len[static_cast<std::size_t>(t - a)];
      if (!(std::abs(x - m) <= opt.max_limb_deviation * m))
        return "limb length not constant (limb " + quoted(l.name) + " is " + shown_m(x) + " m at frame " +
               std::to_string(t) + ", its cycle median " + shown_m(m) + " m)";
    }
  }
  return "";
}

/// Whether the walker faces the way the cycle travels: the body's forward direction (up x the
/// left-to-right hip vector, horizontal, averaged over the cycle) against the pelvis
/// displacement. Negative for a walk played backwards, which otherwise looks like walking.
bool faces_travel(const Joints& j, int a, int b) {
  Eigen::Vector3d facing = Eigen::Vector3d::Zero();
  for (int t = a; t <= b; ++t) {
    Eigen::Vector3d f = kWorldUp.cross(j.at(t, joint::RHip) - j.at(t, joint::LHip));
    f -= f.dot(kWorldUp) * kWorldUp;
    const double n = f.norm();
    if (n > 0) facing += f / n;
  }
  Eigen::Vector3d d = j.at(b, joint::Pelvis) - j.at(a, joint::Pelvis);
  d -= d.dot(kWorldUp) * kWorldUp;
  return facing.dot(d) > 0;
}

}  // namespace

std::vector<double> leg_angle(const Joints& j) {
  std::vector<double> a(j.frames(), kNaN);
  for (int t = 0; t < j.frames(); ++t) {
    const Eigen::Vector3d l = j.at(t, joint::LAnkle) - j.at(t, joint::LHip);
    const Eigen::Vector3d r = j.at(t, joint::RAnkle) - j.at(t, joint::RHip);
    const double nl = l.norm(), nr = r.norm();
    if (!std::isfinite(nl) || !std::isfinite(nr) || nl <= 0 || nr <= 0) continue;
    a[t] = std::acos(std::clamp(l.dot(r) / (nl * nr), -1.0, 1.0));
  }
  return a;
}

CycleDetection detect_cycles(const Joints& j, const CycleOptions& opt) {
  CycleDetection out;
  const int T = j.frames();
  // Loaders refuse other rates (InputError naming the file); this guards any other caller.
  if (!plausible_fps(j.fps)) throw DataError("cycle detection: " + fps_out_of_range(j.fps));
  const double fps = j.fps;
  out.angle = smooth(leg_angle(j), opt.smooth_sigma_s * fps);
  const auto& th = out.angle;

  // 1. Local maxima (plateaus: first sample), then greedy by height with a minimum separation.
  std::vector<int> cand;
  for (int t = 1; t + 1 < T; ++t)
    if (std::isfinite(th[t]) && std::isfinite(th[t - 1]) && std::isfinite(th[t + 1]) && th[t] > th[t - 1] &&
        th[t] >= th[t + 1])
      cand.push_back(t);
  std::vector<int> by_height = cand;
  std::stable_sort(by_height.begin(), by_height.end(), [&](int a, int b) { return th[a] > th[b]; });
  const int min_sep = frames_of(opt.min_peak_separation_s, fps, 1, std::max(T, 1));
  std::vector<int> peaks;
  for (int t : by_height) {
    bool ok = true;
    for (int p : peaks)
      if (std::abs(p - t) < min_sep) {
        ok = false;
        break;
      }
    if (ok) peaks.push_back(t);
  }
  std::sort(peaks.begin(), peaks.end());
  out.maxima = peaks;
  out.maxima_kind.assign(peaks.size(), "too low");
  // 2. Reject maxima far lower than the trial's typical maximum (standing, turning).
  std::vector<double> heights;
  for (int p : peaks) heights.push_back(th[p]);
  const double typical = median(heights);
  std::erase_if(peaks, [&](int p) { return th[p] < opt.min_peak_ratio * typical; });

  // 3. Which leg is behind at each maximum (along the local direction of travel).
  const int half = frames_of(opt.travel_window_s, fps, 1, std::max(T, 1));
  for (int p : peaks) {
    const Eigen::Vector3d dir = travel_direction(j, p, half);
    std::string& kind =
        out.maxima_kind[static_cast<std::size_t>(std::lower_bound(out.maxima.begin(), out.maxima.end(), p) -
                                                 out.maxima.begin())];
    kind = "neither leg behind";
    if (dir.squaredNorm() == 0) continue;  // not travelling: neither
    const double left = (j.at(p, joint::LAnkle) - j.at(p, joint::Pelvis)).dot(dir);
    const double right = (j.at(p, joint::RAnkle) - j.at(p, joint::Pelvis)).dot(dir);
    if (left < 0 && left < right) {
      out.left_behind.push_back(p);
      kind = "left behind";
    } else if (right < 0 && right < left) {
      out.right_behind.push_back(p);
      kind = "right behind";
    }
  }

  // 4. Candidate cycles between consecutive left-behind maxima, then plausibility checks.
  split_cycles_at(j, out.left_behind, out.right_behind, kLegAngleBoundaries, out, opt);
  return out;
}

std::vector<double> smooth_signal(const std::vector<double>& x, double sigma_frames) { return smooth(x, sigma_frames); }

void split_cycles_at(const Joints& j, const std::vector<int>& L, const std::vector<int>& inside,
                     const CycleBoundaryNames& names, CycleDetection& out, const CycleOptions& opt) {
  const int T = j.frames();
  const double fps = j.fps;
  out.kept.clear();
  out.discarded.clear();
  out.implausible.clear();
  out.candidates = 0;
  if (L.empty()) {
    if (T > 0) out.discarded.push_back({0, T, names.none_in_trial});
    return;
  }
  if (L.front() > 0) out.discarded.push_back({0, L.front(), "incomplete cycle at the trial's start"});
  std::vector<double> lengths;
  for (std::size_t i = 0; i + 1 < L.size(); ++i) lengths.push_back(L[i + 1] - L[i]);
  const double typical_len = median(lengths);
  for (std::size_t i = 0; i + 1 < L.size(); ++i) {
    const int a = L[i], b = L[i + 1];
    const double len = b - a, secs = len / fps;
    std::string why;
    const bool has_right = std::any_of(inside.begin(), inside.end(), [&](int r) { return r > a && r < b; });
    bool finite = true;
    for (int t = a; t <= b && finite; ++t) finite = frame_finite(j, t);
    ++out.candidates;
    Eigen::Matrix3d frame;
    if (!finite) why = "missing or non-finite joint data";
    else if (why = implausible_motion(j, a, b, fps, opt); !why.empty())
      out.implausible.push_back(out.discarded.size());  // it is discarded below
    else if (secs < opt.min_cycle_s || secs > opt.max_cycle_s)
      why = "implausible length (" + std::to_string(b - a) + " frames)";
    else if (len > opt.max_cycle_ratio * typical_len || len * opt.max_cycle_ratio < typical_len)
      why = "implausible length (" + std::to_string(b - a) + " frames vs trial median " +
            std::to_string(static_cast<int>(typical_len)) + ")";
    else if (!has_right) why = names.none_inside;
    else if (!heading_frame(j, a, b, frame, opt.min_displacement_m)) why = "no forward displacement";
    else if (!faces_travel(j, a, b)) why = "walking backwards (facing opposite to the direction of travel)";
    if (why.empty()) out.kept.push_back({a, b});
    else out.discarded.push_back({a, b, why});
  }
  if (L.back() < T) out.discarded.push_back({L.back(), T, "incomplete cycle at the trial's end"});
}

}  // namespace gaitflow
