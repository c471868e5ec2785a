#pragma once
// Sagittal joint angles (method.md §9, "Joint angles"): hip and knee flexion, and ankle
// dorsiflexion where the trial has feet (Joints::feet), in the sagittal plane of the walker's
// heading, in degrees.
//
// Every segment vector is projected onto the sagittal plane, whose axes are the heading's
// forward f and the world up u (nodes/postures.hpp heading_frame: rows forward, left, up); a
// vector v becomes (v·f, v·u). With the 2-D cross product a × b = a_f b_u − a_u b_f:
//   hip flexion    = atan2(d × s, d · s),  d = −trunk (neck → pelvis), s = thigh (hip → knee):
//                    0 with the thigh along the trunk, positive with the knee in front;
//   knee flexion   = atan2(k × s, s · k),  k = shank (knee → ankle): 0 for a straight leg,
//                    positive when the shank folds back behind the thigh's line;
//   ankle dorsiflexion = atan2(k × e, k · e) − 90°,  e = foot (heel → toe): 0 with the foot at a
//                    right angle to the shank, positive with the toes raised towards the shank.
// The trunk is the body model's pelvis → neck (its 15 joints have no pelvis markers); the foot is
// the heel-toe line of the markers (no static calibration trial), so its zero is offset from a
// lab's by the markers' heights above the sole, while its range of motion is not.
#include <Eigen/Core>
#include <array>
#include <string_view>

#include "engine/messages.hpp"

namespace gaitflow {

inline constexpr int kJointAngles = 6;
/// Column order of every joint-angle array.
inline constexpr std::array<std::string_view, kJointAngles> kJointAngleNames{
    "left_hip_flexion",   "right_hip_flexion",       "left_knee_flexion",
    "right_knee_flexion", "left_ankle_dorsiflexion", "right_ankle_dorsiflexion"};
namespace angle {
inline constexpr int LHip = 0, RHip = 1, LKnee = 2, RKnee = 3, LAnkle = 4, RAnkle = 5;
}

/// The three angles of one side from its segment vectors (world coordinates), in degrees;
/// `forward` and `up` are the sagittal axes (unit, orthogonal).
double hip_flexion_deg(const Eigen::Vector3d& trunk, const Eigen::Vector3d& thigh, const Eigen::Vector3d& forward,
                       const Eigen::Vector3d& up);
double knee_flexion_deg(const Eigen::Vector3d& thigh, const Eigen::Vector3d& shank, const Eigen::Vector3d& forward,
                        const Eigen::Vector3d& up);
double ankle_dorsiflexion_deg(const Eigen::Vector3d& shank, const Eigen::Vector3d& foot,
                              const Eigen::Vector3d& forward, const Eigen::Vector3d& up);

/// The axes sagittal_angles() takes for frames a..b: heading_frame() (rows forward, left, up),
/// or, where the walker did not travel, the world's x forward, −z left, y up.
Eigen::Matrix3d sagittal_axes(const Joints& j, int a, int b);

/// The angles of frames from..to inclusive: [to − from + 1, 6] in kJointAngleNames order, in the
/// sagittal plane of `heading` (rows forward, left, up). The ankle columns are NaN when the trial
/// has no feet; any angle is NaN in a frame where one of its joints is.
RowMatrix sagittal_angles(const Joints& j, int from, int to, const Eigen::Matrix3d& heading);

}  // namespace gaitflow
