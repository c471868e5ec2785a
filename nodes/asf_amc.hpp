#pragma once
// Acclaim ASF (skeleton) + AMC (motion) parsers and forward kinematics (method.md §1).
//
// Conventions (Acclaim / CMU): a bone's `axis a1 a2 a3 ORDER` gives its local frame C
// (rotations applied in ORDER, so "XYZ" is C = Rz·Ry·Rx); its motion rotation M is built from
// the AMC values in `dof` order the same way; the bone's global rotation is
// R = R_parent · C · M · C⁻¹ and its end point is start + length · R · direction. The root's
// translation and rotation come from `:root order`, its frame from `axis` + `orientation`.
// Lengths and translations are scaled to metres by `:units length L` (m = value / L · 0.0254);
// angles are degrees unless `:units angle rad` / AMC `:RADIANS`.
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "engine/messages.hpp"

namespace gaitflow {

struct AsfBone {
  std::string name;
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();  // unit, in the bone's parent-global frame
  double length = 0;                                    // metres
  Eigen::Matrix3d C = Eigen::Matrix3d::Identity();      // local frame (from `axis`)
  std::vector<int> dof;  // rotation/translation channels in AMC order: 0..2 = rx,ry,rz; 3..5 = tx,ty,tz
  int parent = -1;       // index into Skeleton::bones, -1 = root
};

struct Skeleton {
  std::string file;
  double length_to_m = 0.0254 / 0.45;
  bool degrees = true;
  std::vector<int> root_order;  // channels of the AMC root line (0..2 rx..rz, 3..5 tx..tz)
  Eigen::Matrix3d root_C = Eigen::Matrix3d::Identity();
  Eigen::Vector3d root_position = Eigen::Vector3d::Zero();  // metres
  std::vector<AsfBone> bones;                               // in an order where every parent precedes its children
  int find(std::string_view name) const;                    // -1 when absent
};

/// Parses an ASF file. Throws InputError naming the file and line.
Skeleton parse_asf(const std::string& path);
Skeleton parse_asf_text(std::string_view text, const std::string& name_for_errors);

/// Parses an AMC file against `skel` and runs forward kinematics into the 15-joint body model,
/// and Joints::feet when the skeleton has lfoot and rfoot: toe = end of ltoes/rtoes (of the foot
/// bone without toes), heel = the ankle dropped by the foot bone's rest-pose vertical extent,
/// rigidly with the foot (method.md "Gait events").
/// Throws InputError naming the file and line (or frame) for truncated frames, unknown bones,
/// wrong value counts, non-numeric or non-finite values.
Joints load_amc(const std::string& amc_path, const Skeleton& skel);
Joints load_amc_text(std::string_view text, const Skeleton& skel, const std::string& name_for_errors);

}  // namespace gaitflow
