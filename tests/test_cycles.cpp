// Walking cycles (method.md §3) on a synthetic gait with known boundaries and on the paper set.
#include <cmath>
#include <string>
#include <tuple>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/body_model.hpp"
#include "nodes/cycles.hpp"
#include "nodes/postures.hpp"
#include "nodes/detail/text_lines.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// A walker along world +x at 1.2 m/s whose legs swing ±A about the vertical with period T
/// frames: the left leg is furthest behind at t = t0 + 3T/4 + kT. `stand` frames of standing
/// (legs together, not moving) come first.
Joints synthetic_gait(int frames, int period, int t0, int stand = 0) {
  Joints j;
  j.fps = 120;
  j.xyz.setZero(frames, 3 * kJoints);
  const double A = 0.35, leg = 0.85, v = 1.2 / 120.0;
  for (int t = 0; t < frames; ++t) {
    const int w = std::max(0, t - stand);  // walking time
    const double phi = t < stand ? 0.0 : A * std::sin(2 * kPi * (t - t0) / period);
    const Eigen::Vector3d pelvis(v * w, 0.9, 0.0);
    auto set = [&](int k, const Eigen::Vector3d& p) { j.xyz.row(t).segment<3>(3 * k) = p.transpose(); };
    const Eigen::Vector3d lhip = pelvis + Eigen::Vector3d(0, 0, -0.1), rhip = pelvis + Eigen::Vector3d(0, 0, 0.1);
    const Eigen::Vector3d ldir(std::sin(phi), -std::cos(phi), 0), rdir(std::sin(-phi), -std::cos(-phi), 0);
    set(joint::LHip, lhip);
    set(joint::RHip, rhip);
    set(joint::LKnee, lhip + 0.5 * leg * ldir);
    set(joint::LAnkle, lhip + leg * ldir);
    set(joint::RKnee, rhip + 0.5 * leg * rdir);
    set(joint::RAnkle, rhip + leg * rdir);
    set(joint::LShoulder, pelvis + Eigen::Vector3d(0, 0.5, -0.2));
    set(joint::RShoulder, pelvis + Eigen::Vector3d(0, 0.5, 0.2));
    set(joint::LElbow, pelvis + Eigen::Vector3d(-0.5 * phi * 0.3, 0.2, -0.22));
    set(joint::RElbow, pelvis + Eigen::Vector3d(0.5 * phi * 0.3, 0.2, 0.22));
    set(joint::LWrist, pelvis + Eigen::Vector3d(-phi * 0.3, -0.05, -0.22));
    set(joint::RWrist, pelvis + Eigen::Vector3d(phi * 0.3, -0.05, 0.22));
    set(joint::Head, pelvis + Eigen::Vector3d(0, 0.75, 0));
  }
  complete_derived_joints(j);
  return j;
}

}  // namespace

TEST_CASE("A synthetic gait with known cycle boundaries is split exactly", "[cycles]") {
  const Joints j = synthetic_gait(500, 120, 10);
  const CycleDetection det = detect_cycles(j);
  REQUIRE(det.left_behind == std::vector<int>{100, 220, 340, 460});
  REQUIRE(det.right_behind == std::vector<int>{40, 160, 280, 400});
  REQUIRE(det.kept.size() == 3);
  for (int i = 0; i < 3; ++i) {
    CHECK(det.kept[i].start == 100 + 120 * i);
    CHECK(det.kept[i].stop == 220 + 120 * i);
  }
  // The partial cycles at both ends are recorded with their reason.
  REQUIRE(det.discarded.size() == 2);
  CHECK(det.discarded[0].start == 0);
  CHECK(det.discarded[0].stop == 100);
  CHECK(det.discarded[0].reason.find("incomplete") != std::string::npos);
  CHECK(det.discarded[1].start == 460);
  CHECK(det.discarded[1].stop == 500);
}

TEST_CASE("Cycles with missing data or standing are discarded with their reason", "[cycles]") {
  SECTION("a NaN frame inside the second cycle") {
    Joints j = synthetic_gait(500, 120, 10);
    j.xyz(250, 3 * joint::Head + 1) = std::nan("");
    const CycleDetection det = detect_cycles(j);
    REQUIRE(det.kept.size() == 2);
    CHECK(det.kept[0].start == 100);
    CHECK(det.kept[1].start == 340);
    bool found = false;
    for (const auto& d : det.discarded)
      if (d.start == 220 && d.stop == 340) {
        found = true;
        CHECK(d.reason.find("non-finite") != std::string::npos);
      }
    CHECK(found);
  }
  SECTION("standing first: no spurious maxima while the legs are together") {
    const Joints j = synthetic_gait(700, 120, 10, 200);
    const CycleDetection det = detect_cycles(j);
    for (int p : det.left_behind) CHECK(p > 200);
    for (int p : det.right_behind) CHECK(p > 200);
    REQUIRE(det.kept.size() == 3);
    for (const auto& c : det.kept) CHECK(c.stop - c.start == 120);
  }
  SECTION("cycles outside the plausible duration are discarded as implausible") {
    const Joints j = synthetic_gait(500, 120, 10);
    CycleOptions opt;
    opt.max_cycle_s = 0.9;  // the synthetic cycles last 1.0 s
    const CycleDetection det = detect_cycles(j, opt);
    CHECK(det.kept.empty());
    int implausible = 0;
    for (const auto& d : det.discarded) implausible += d.reason.find("implausible length") != std::string::npos;
    CHECK(implausible == 3);
  }
}

namespace {

/// The discarded cycle [start, stop) of `det` (its reason), or "" when there is none.
std::string reason_of(const CycleDetection& det, std::int64_t start, std::int64_t stop) {
  for (const auto& d : det.discarded)
    if (d.start == start && d.stop == stop) return d.reason;
  return "";
}

/// Moves every joint of frame t by `d`.
void shift_frame(Joints& j, int t, const Eigen::Vector3d& d) {
  for (int k = 0; k < kJoints; ++k) j.xyz.row(t).segment<3>(3 * k) += d.transpose();
}

}  // namespace

TEST_CASE("Cycles with implausible motion are discarded with their reason", "[cycles]") {
  // Review D10: finite values no body produces were kept as walking.
  SECTION("a one-frame jump of 1e300 m, or of 56 km, inside the second cycle") {
    for (double jump : {1e300, 5.6e4}) {
      Joints j = synthetic_gait(500, 120, 10);
      shift_frame(j, 250, Eigen::Vector3d(jump, 0, 0));
      const CycleDetection det = detect_cycles(j);
      INFO("jump " << jump);
      REQUIRE(det.kept.size() == 2);
      CHECK(det.kept[0].start == 100);
      CHECK(det.kept[1].start == 340);
      const std::string why = reason_of(det, 220, 340);
      INFO(why);
      CHECK(why.starts_with("implausible joint speed (joint 'pelvis' moves "));
      CHECK(why.ends_with(" m/s at frame 250)"));
    }
    Joints j = synthetic_gait(500, 120, 10);
    shift_frame(j, 250, Eigen::Vector3d(5.6e4 / 120, 0, 0));  // 56 km/s for one frame
    CHECK(reason_of(detect_cycles(j), 220, 340) ==            // + the walk's own 1.2 m/s
          "implausible joint speed (joint 'pelvis' moves 56001 m/s at frame 250)");
  }
  SECTION("a shank that stretches slowly (no fast joint) to three times its length") {
    Joints j = synthetic_gait(500, 120, 10);
    for (int t = 220; t <= 340; ++t) {
      const double grow = 2 * std::sin(kPi * (t - 220) / 120.0);  // 0 at the cycle's ends
      const Eigen::Vector3d knee = j.at(t, joint::LKnee), ankle = j.at(t, joint::LAnkle);
      j.xyz.row(t).segment<3>(3 * joint::LAnkle) = (ankle + grow * (ankle - knee)).transpose();
    }
    const CycleDetection det = detect_cycles(j);
    const std::string why = reason_of(det, 220, 340);
    INFO(why);
    CHECK(why.starts_with("limb length not constant (limb 'left_leg' is "));
    CHECK(why.find("its cycle median") != std::string::npos);
    CHECK(det.kept.size() == 2);
  }
  SECTION("a walker 100 km from the origin: every cycle is implausible") {
    Joints j = synthetic_gait(500, 120, 10);
    for (int t = 0; t < j.frames(); ++t) shift_frame(j, t, Eigen::Vector3d(1e5, 0, 0));
    const CycleDetection det = detect_cycles(j);
    CHECK(det.kept.empty());
    for (int a : {100, 220, 340})
      CHECK(reason_of(det, a, a + 120).starts_with("implausible position (joint 'pelvis' has a coordinate of 1"));
  }
  SECTION("plain walking passes every check") {
    const CycleDetection det = detect_cycles(synthetic_gait(500, 120, 10));
    CHECK(det.kept.size() == 3);
    CHECK(det.discarded.size() == 2);  // the incomplete ends only
  }
}

TEST_CASE("A walk played backwards is not a walking cycle", "[cycles]") {
  // Review D16: the frames in reverse order still have leg-angle maxima and travel, but the
  // walker moves away from the way it faces.
  const Joints fwd = synthetic_gait(500, 120, 10);
  Joints back = fwd;
  back.xyz = fwd.xyz.colwise().reverse();
  const CycleDetection det = detect_cycles(back);
  CHECK(det.kept.empty());
  int backwards = 0;
  for (const auto& d : det.discarded)
    backwards += d.reason == "walking backwards (facing opposite to the direction of travel)";
  CHECK(backwards == 3);
}

TEST_CASE("Frame rates outside 1..10000 Hz are refused, not overflowed", "[cycles]") {
  // 1e12 fps made ceil(3 sigma) overflow an int in the smoothing (SIGSEGV); 0 was taken as 120.
  for (double fps : {1e12, 1e300, 20000.0, 0.5, 0.0, -120.0, std::nan(""), HUGE_VAL}) {
    INFO("fps " << fps);
    Joints j = synthetic_gait(500, 120, 10);
    j.fps = fps;
    REQUIRE_THROWS_AS(detect_cycles(j), DataError);
    REQUIRE_THROWS_WITH(detect_cycles(j), Catch::Contains("1..10000 Hz"));
  }
  // The bounds themselves work: every window stays within the trial.
  for (double fps : {1.0, 10000.0}) {
    Joints j = synthetic_gait(500, 120, 10);
    j.fps = fps;
    REQUIRE_NOTHROW(detect_cycles(j));
  }
}

TEST_CASE("On the paper set every kept cycle starts and ends at a left-leg-behind maximum", "[cycles][real]") {
  GAITFLOW_REQUIRE_DATA();
  int kept = 0;
  for (const auto& id : paper_trials()) {
    const TrialSpec t = locate_trial(id, test::data_dir(), Format::Amc);
    const Joints j = load_amc(t.path, parse_asf(t.skeleton));
    const CycleDetection det = detect_cycles(j);
    const std::vector<double> raw = leg_angle(j);
    for (const Cycle& c : det.kept) {
      ++kept;
      INFO(id << " cycle [" << c.start << "," << c.stop << ")");
      Eigen::Matrix3d axes;
      REQUIRE(heading_frame(j, static_cast<int>(c.start), static_cast<int>(c.stop), axes));
      for (const std::int64_t f : {c.start, c.stop}) {
        const int b = static_cast<int>(f);
        // a maximum of the leg angle: no frame within ±5 frames has a larger (smoothed) angle,
        // and the raw angle is within 2 degrees of its local maximum
        double best_raw = 0;
        for (int k = -5; k <= 5; ++k) {
          const int u = b + k;
          if (u < 0 || u >= static_cast<int>(det.angle.size())) continue;  // near the trial's ends
          CHECK(det.angle[b] >= det.angle[u]);
          best_raw = std::max(best_raw, raw[u]);
        }
        CHECK(raw[b] > best_raw - 2 * kPi / 180);
        // left ankle behind the pelvis along the cycle's direction of travel
        const Eigen::Vector3d fwd = axes.row(0).transpose();
        CHECK((j.at(b, joint::LAnkle) - j.at(b, joint::Pelvis)).dot(fwd) < 0);
        CHECK((j.at(b, joint::RAnkle) - j.at(b, joint::Pelvis)).dot(fwd) > 0);
      }
      // plausible duration and walking speed
      const double secs = static_cast<double>(c.stop - c.start) / j.fps;
      CHECK(secs > 0.8);
      CHECK(secs < 1.5);
      const Eigen::Vector3d d =
          j.at(static_cast<int>(c.stop), joint::Pelvis) - j.at(static_cast<int>(c.start), joint::Pelvis);
      const double speed = (d - d.dot(kWorldUp) * kWorldUp).norm() / secs;
      CHECK(speed > 0.7);
      CHECK(speed < 2.0);
    }
  }
  CHECK(kept >= 100);
}

TEST_CASE("07_01 with implausible values in its cycle, or played backwards, keeps no cycle", "[cycles][real]") {
  // The review's reproductions (D10, D16) on the real file: frame 200 of 07_01.amc (row 199)
  // lies inside its one kept cycle.
  GAITFLOW_REQUIRE_DATA();
  const TrialSpec t = locate_trial("07_01", test::data_dir(), Format::Amc);
  const Skeleton skel = parse_asf(t.skeleton);
  const std::string amc = text::read_file(t.path);
  const CycleDetection clean = detect_cycles(load_amc_text(amc, skel, "07_01.amc"));
  REQUIRE(clean.kept.size() == 1);
  REQUIRE(clean.kept[0].start < 199);
  REQUIRE(clean.kept[0].stop > 199);
  /// 07_01.amc with the first value after `bone ` in frame 200 replaced by `value`.
  auto edited = [&](const std::string& bone, const std::string& value) {
    std::string s = amc;
    const std::size_t frame = s.find("\n200\n");
    REQUIRE(frame != std::string::npos);
    const std::size_t at = s.find("\n" + bone + " ", frame) + bone.size() + 2;
    s.replace(at, s.find_first_of(" \r\n", at) - at, value);
    return s;
  };
  for (const auto& [bone, value, needle] :
       {std::tuple<std::string, std::string, std::string>{"root", "1e300", "implausible joint speed (joint 'pelvis'"},
        {"root", "1e6", "implausible joint speed (joint 'pelvis' moves 6"},
        {"rtibia", "1e300", "implausible joint speed (joint 'right_ankle'"}}) {
    INFO(bone << " = " << value);
    const CycleDetection det = detect_cycles(load_amc_text(edited(bone, value), skel, "07_01.amc"));
    CHECK(det.kept.empty());
    const std::string why = reason_of(det, clean.kept[0].start, clean.kept[0].stop);
    INFO(why);
    CHECK(why.starts_with(needle));
  }
  Joints back = load_amc_text(amc, skel, "07_01.amc");
  back.xyz = back.xyz.colwise().reverse().eval();
  const CycleDetection det = detect_cycles(back);
  CHECK(det.kept.empty());
  bool backwards = false;
  for (const auto& d : det.discarded) backwards |= d.reason.starts_with("walking backwards");
  CHECK(backwards);
}
