#include "nodes/postures.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <limits>

#include "nodes/body_model.hpp"

namespace gaitflow {

bool heading_frame(const Joints& j, int a, int b, Eigen::Matrix3d& frame, double min_displacement) {
  const Eigen::Vector3d d = j.at(b, joint::Pelvis) - j.at(a, joint::Pelvis);
  const Eigen::Vector3d horizontal = d - d.dot(kWorldUp) * kWorldUp;
  const double n = horizontal.norm();
  if (!(n >= min_displacement)) return false;
  const Eigen::Vector3d x = horizontal / n;
  const Eigen::Vector3d& z = kWorldUp;
  const Eigen::Vector3d y = z.cross(x);
  frame.row(0) = x.transpose();
  frame.row(1) = y.transpose();
  frame.row(2) = z.transpose();
  return true;
}

Eigen::Matrix3d world_frame() { return Eigen::Matrix3d::Identity(); }

RowMatrix compute_postures(const Joints& j, int from, int to, const Eigen::Matrix3d& frame) {
  const int n = to - from + 1;
  RowMatrix out(n, kPostureDim);
  constexpr double kMinLimb = 1e-9;  // metres: anything shorter has no direction
  for (int t = 0; t < n; ++t) {
    for (int l = 0; l < kLimbs; ++l) {
      const Eigen::Vector3d v = j.at(from + t, kLimbTable[l].child) - j.at(from + t, kLimbTable[l].parent);
      const double len = v.norm();
      Eigen::Vector3d u;
      if (std::isfinite(len) && len > kMinLimb) u = frame * (v / len);
      else u.setConstant(std::numeric_limits<double>::quiet_NaN());
      out.row(t).segment<3>(3 * l) = u.transpose();
    }
  }
  return out;
}

std::vector<std::string> posture_column_names() {
  std::vector<std::string> c;
  for (const auto& l : kLimbTable)
    for (const char* x : {"_x", "_y", "_z"}) c.push_back(std::string(l.name) + x);
  return c;
}

}  // namespace gaitflow
