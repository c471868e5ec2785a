#pragma once
// method.md §2: postures as the 36 direction cosines of the 12 limbs.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// World vertical of the joint data (the store keeps every trial Y-up, CMU convention).
inline const Eigen::Vector3d kWorldUp{0.0, 1.0, 0.0};

/// Heading frame of frames a..b: rows are the axes x (forward: horizontal pelvis displacement
/// from frame a to frame b), y = z × x (the subject's left) and z (world up), in world
/// coordinates. Multiplying a world vector by it gives its heading-frame components.
/// Returns false (frame untouched) when the horizontal displacement is below `min_displacement`
/// metres, i.e. the subject did not travel.
bool heading_frame(const Joints& j, int a, int b, Eigen::Matrix3d& frame, double min_displacement = 1e-3);

/// Rows of the world frame used by `--frame world`: the identity, so cosines are relative to
/// CMU's world axes (x, y = up, z).
Eigen::Matrix3d world_frame();

/// Postures of frames `from..to` inclusive, expressed in `frame` (rows = axes): row t-from holds
/// limb l's unit vector in columns 3l..3l+2 (method.md §1 order). A zero-length or non-finite limb
/// gives NaNs in that row (the caller discards the cycle and says why).
RowMatrix compute_postures(const Joints& j, int from, int to, const Eigen::Matrix3d& frame);

/// The 36 posture columns by name, in store order: limb l's x, y, z in columns 3l..3l+2 ("hip_x"
/// ... "right_forearm_z"; the CSV export's headers and the Python package's POSTURE_COLUMNS).
std::vector<std::string> posture_column_names();

}  // namespace gaitflow
