// Postures (method.md §2): unit direction cosines, heading frame invariant to the walking direction.
#include <Eigen/Geometry>

#include "engine/config.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/body_model.hpp"
#include "nodes/cycles.hpp"
#include "nodes/postures.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {
Joints load_trial(const std::string& id) {
  const TrialSpec t = locate_trial(id, test::data_dir(), Format::Amc);
  return load_amc(t.path, parse_asf(t.skeleton));
}
Joints rotate_about_vertical(const Joints& j, double radians, const Eigen::Vector3d& shift) {
  const Eigen::Matrix3d R = Eigen::AngleAxisd(radians, kWorldUp).toRotationMatrix();
  Joints out = j;
  for (int t = 0; t < j.frames(); ++t)
    for (int k = 0; k < kJoints; ++k) out.xyz.row(t).segment<3>(3 * k) = (R * j.at(t, k) + shift).transpose();
  return out;
}
}  // namespace

TEST_CASE("Every limb vector of a posture has unit norm", "[postures][real]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_trial("35_01");
  Eigen::Matrix3d axes;
  REQUIRE(heading_frame(j, 0, j.frames() - 1, axes));
  const RowMatrix p = compute_postures(j, 0, j.frames() - 1, axes);
  REQUIRE(p.rows() == j.frames());
  REQUIRE(p.cols() == 36);
  for (int t = 0; t < p.rows(); ++t)
    for (int l = 0; l < kLimbs; ++l) CHECK(p.row(t).segment<3>(3 * l).norm() == Approx(1.0).margin(1e-12));
  // The heading frame is orthonormal and right-handed with z = world up.
  CHECK((axes * axes.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-12);
  CHECK(axes.determinant() == Approx(1.0));
  CHECK((axes.row(2).transpose() - kWorldUp).norm() < 1e-15);
}

TEST_CASE("Heading-frame postures are unchanged when the trial is rotated about the vertical", "[postures][real]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_trial("07_02");
  const CycleDetection det = detect_cycles(j);
  REQUIRE(!det.kept.empty());
  const int a = static_cast<int>(det.kept[0].start), b = static_cast<int>(det.kept[0].stop);
  Eigen::Matrix3d f0;
  REQUIRE(heading_frame(j, a, b, f0));
  const RowMatrix p0 = compute_postures(j, a, b, f0);
  for (double angle : {0.3, 1.7, -2.9, 3.14159}) {
    const Joints r = rotate_about_vertical(j, angle, Eigen::Vector3d(1.5, 0.0, -4.0));
    Eigen::Matrix3d f1;
    REQUIRE(heading_frame(r, a, b, f1));
    const RowMatrix p1 = compute_postures(r, a, b, f1);
    CHECK((p1 - p0).cwiseAbs().maxCoeff() < 1e-9);
    // World-frame cosines do change (so the check above is not vacuous).
    const RowMatrix w0 = compute_postures(j, a, b, world_frame()), w1 = compute_postures(r, a, b, world_frame());
    CHECK((w1 - w0).cwiseAbs().maxCoeff() > 0.1);
  }
}

TEST_CASE("A zero-length limb gives a NaN posture, never a silent number", "[postures]") {
  Joints j;
  j.xyz = RowMatrix::Random(3, 3 * kJoints);
  j.xyz.row(1).segment<3>(3 * joint::LKnee) = j.xyz.row(1).segment<3>(3 * joint::LHip);
  const RowMatrix p = compute_postures(j, 0, 2, world_frame());
  CHECK(p.row(0).allFinite());
  CHECK(std::isnan(p(1, 3 * 4)));  // left thigh (limb 4) of frame 1
  CHECK(p.row(2).allFinite());
}
