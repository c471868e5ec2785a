// Sagittal joint angles; see joint_angles.hpp.
#include "nodes/joint_angles.hpp"

#include <cmath>
#include <limits>

#include "nodes/body_model.hpp"
#include "nodes/postures.hpp"

namespace gaitflow {
namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;

/// atan2(a × b, a · b) of the sagittal projections of a and b, in degrees.
double planar_angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& f,
                    const Eigen::Vector3d& u) {
  const double af = a.dot(f), au = a.dot(u), bf = b.dot(f), bu = b.dot(u);
  return std::atan2(af * bu - au * bf, af * bf + au * bu) * kDeg;
}

}  // namespace

double hip_flexion_deg(const Eigen::Vector3d& trunk, const Eigen::Vector3d& thigh, const Eigen::Vector3d& forward,
                       const Eigen::Vector3d& up) {
  return planar_angle(-trunk, thigh, forward, up);
}

double knee_flexion_deg(const Eigen::Vector3d& thigh, const Eigen::Vector3d& shank, const Eigen::Vector3d& forward,
                        const Eigen::Vector3d& up) {
  return planar_angle(shank, thigh, forward, up);
}

double ankle_dorsiflexion_deg(const Eigen::Vector3d& shank, const Eigen::Vector3d& foot,
                              const Eigen::Vector3d& forward, const Eigen::Vector3d& up) {
  return planar_angle(shank, foot, forward, up) - 90.0;
}

Eigen::Matrix3d sagittal_axes(const Joints& j, int a, int b) {
  Eigen::Matrix3d axes;
  if (!heading_frame(j, a, b, axes)) axes << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return axes;
}

RowMatrix sagittal_angles(const Joints& j, int from, int to, const Eigen::Matrix3d& heading) {
  const Eigen::Vector3d f = heading.row(0).transpose(), u = heading.row(2).transpose();
  const bool feet = j.feet.rows() == j.xyz.rows() && j.feet.cols() == 12;
  RowMatrix out(to - from + 1, kJointAngles);
  out.setConstant(std::numeric_limits<double>::quiet_NaN());
  for (int t = from; t <= to; ++t) {
    auto row = out.row(t - from);
    const Eigen::Vector3d trunk = j.at(t, joint::Neck) - j.at(t, joint::Pelvis);
    const std::array<int, 2> hip{joint::LHip, joint::RHip}, knee{joint::LKnee, joint::RKnee},
        ankle{joint::LAnkle, joint::RAnkle};
    for (int s = 0; s < 2; ++s) {
      const Eigen::Vector3d thigh = j.at(t, knee[s]) - j.at(t, hip[s]);
      const Eigen::Vector3d shank = j.at(t, ankle[s]) - j.at(t, knee[s]);
      row(angle::LHip + s) = hip_flexion_deg(trunk, thigh, f, u);
      row(angle::LKnee + s) = knee_flexion_deg(thigh, shank, f, u);
      if (feet) {
        const Eigen::Vector3d heel = j.feet.row(t).segment<3>(6 * s).transpose();
        const Eigen::Vector3d toe = j.feet.row(t).segment<3>(6 * s + 3).transpose();
        row(angle::LAnkle + s) = ankle_dorsiflexion_deg(shank, toe - heel, f, u);
      }
    }
  }
  return out;
}

}  // namespace gaitflow
