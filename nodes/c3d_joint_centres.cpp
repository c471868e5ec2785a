// Anatomical joint centres from markers; see c3d_joint_centres.hpp.
#include "nodes/c3d_joint_centres.hpp"

#include <Eigen/Geometry>

namespace gaitflow {

SegmentFrame thorax_frame(const Eigen::Vector3d& c7, const Eigen::Vector3d& clav, const Eigen::Vector3d& strn,
                          const Eigen::Vector3d& t10) {
  SegmentFrame f;
  f.origin = clav;
  const Eigen::Vector3d low = 0.5 * (strn + t10);
  f.y = (0.5 * (clav + c7) - low).normalized();
  // (C7 - IJ) points back, (low - IJ) down: back x down = right.
  const Eigen::Vector3d right = (c7 - clav).cross(low - clav).normalized();
  f.x = f.y.cross(right).normalized();
  f.z = f.x.cross(f.y);
  return f;
}

SegmentFrame pelvis_frame(const Eigen::Vector3d& lasi, const Eigen::Vector3d& rasi, const Eigen::Vector3d& mid_psis) {
  SegmentFrame f;
  f.origin = 0.5 * (lasi + rasi);
  f.z = (rasi - lasi).normalized();
  const Eigen::Vector3d fwd = f.origin - mid_psis;
  f.x = (fwd - fwd.dot(f.z) * f.z).normalized();
  f.y = f.z.cross(f.x);
  return f;
}

std::array<Eigen::Vector3d, 2> shoulder_joint_centres(const Eigen::Vector3d& lsho, const Eigen::Vector3d& rsho,
                                                      const SegmentFrame& thorax, double fraction) {
  const Eigen::Vector3d drop = fraction * (rsho - lsho).norm() * thorax.y;
  return {lsho - drop, rsho - drop};
}

Eigen::Vector3d medial_joint_centre(const Eigen::Vector3d& marker, const Eigen::Vector3d& proximal,
                                    const Eigen::Vector3d& medial, double offset) {
  const Eigen::Vector3d s = (marker - proximal).normalized();
  const Eigen::Vector3d m = (medial - medial.dot(s) * s).normalized();
  return marker + offset * m;
}

Eigen::Vector3d wrist_joint_centre(const Eigen::Vector3d& wra, const Eigen::Vector3d& wrb, const Eigen::Vector3d& elbow,
                                   bool left, double offset) {
  const Eigen::Vector3d mid = 0.5 * (wra + wrb);
  const Eigen::Vector3d n = (elbow - mid).cross(wrb - wra).normalized();
  return mid + (left ? offset : -offset) * n;
}

}  // namespace gaitflow
