// The same trial (07_01) from AMC, BVH and C3D describes the same motion.
#include <Eigen/Geometry>
#include <cmath>
#include <fstream>
#include <map>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/body_model.hpp"
#include "nodes/bvh.hpp"
#include "nodes/c3d.hpp"
#include "nodes/format_alignment.hpp"
#include "nodes/format_calibration.hpp"
#include "pipelines/ingest.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

/// Angle at joint `mid` between the segments to `a` and `b`, per frame (degrees).
std::vector<double> joint_angle(const Joints& j, int a, int mid, int b) {
  std::vector<double> out;
  for (int t = 0; t < j.frames(); ++t) {
    const Eigen::Vector3d u = j.at(t, a) - j.at(t, mid), v = j.at(t, b) - j.at(t, mid);
    out.push_back(std::acos(std::clamp(u.dot(v) / (u.norm() * v.norm()), -1.0, 1.0)) * 180.0 / 3.14159265358979);
  }
  return out;
}

double correlation(const std::vector<double>& x, const std::vector<double>& y) {
  REQUIRE(x.size() == y.size());
  const double n = static_cast<double>(x.size());
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    mx += x[i] / n;
    my += y[i] / n;
  }
  double sxy = 0, sxx = 0, syy = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
    syy += (y[i] - my) * (y[i] - my);
  }
  return sxy / std::sqrt(sxx * syy);
}

}  // namespace

TEST_CASE("07_01 from AMC, BVH and C3D: same frames, knee and elbow angles correlate > 0.9", "[formats][real]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string dir = test::data_dir();
  const TrialSpec amc = locate_trial("07_01", dir, Format::Amc);
  const Joints a = load_amc(amc.path, parse_asf(amc.skeleton));
  const Joints b = load_bvh(locate_trial("07_01", dir, Format::Bvh).path);
  const Joints c = load_c3d(locate_trial("07_01", dir, Format::C3d).path);
  REQUIRE(a.frames() == 316);
  REQUIRE(b.frames() == a.frames());
  REQUIRE(c.frames() == a.frames());
  struct Angle {
    const char* name;
    int p, m, q;
  };
  const Angle angles[] = {{"left knee", joint::LHip, joint::LKnee, joint::LAnkle},
                          {"right knee", joint::RHip, joint::RKnee, joint::RAnkle},
                          {"left elbow", joint::LShoulder, joint::LElbow, joint::LWrist},
                          {"right elbow", joint::RShoulder, joint::RElbow, joint::RWrist}};
  for (const auto& ang : angles) {
    INFO(ang.name);
    const auto ka = joint_angle(a, ang.p, ang.m, ang.q), kb = joint_angle(b, ang.p, ang.m, ang.q),
               kc = joint_angle(c, ang.p, ang.m, ang.q);
    CHECK(correlation(ka, kb) > 0.9);
    // The C3D hips are, per SPEC §1 (the CMU set), the mean of the waist markers (LFWT/LBWT:
    // front and back of the pelvis), about 10 cm above the hip joint centre the skeleton uses. So
    // the marker knee angle never reaches the skeleton's full extension and the extension phase
    // differs; the flexion peaks agree in time and size. Measured on 07_01: knees 0.899 (left),
    // 0.849 (right), elbows > 0.99 (with `--markers cmu-anatomical`: knees 0.941, 0.899).
    const double floor = ang.m == joint::LKnee || ang.m == joint::RKnee ? 0.8 : 0.9;
    CHECK(correlation(ka, kc) > floor);
    CHECK(correlation(kb, kc) > floor);
  }
  // Same walking speed from each source (pelvis, horizontal, over the whole trial).
  auto speed = [](const Joints& j) {
    Eigen::Vector3d d = j.at(j.frames() - 1, joint::Pelvis) - j.at(0, joint::Pelvis);
    d.y() = 0;
    return d.norm() / ((j.frames() - 1) / j.fps);
  };
  CHECK(speed(a) > 1.0);
  CHECK(speed(a) < 2.0);
  CHECK(speed(b) == Approx(speed(a)).epsilon(0.02));
  CHECK(speed(c) == Approx(speed(a)).epsilon(0.05));
}

TEST_CASE("Walking speed of every paper trial is plausible", "[formats][real]") {
  GAITFLOW_REQUIRE_DATA();
  // Mean speed over the middle half of the trial (the subjects start and stop at the ends).
  std::vector<double> speeds;
  for (const auto& id : paper_trials()) {
    const TrialSpec t = locate_trial(id, test::data_dir(), Format::Amc);
    const Joints j = load_amc(t.path, parse_asf(t.skeleton));
    const int a = j.frames() / 4, b = 3 * j.frames() / 4;
    Eigen::Vector3d d = j.at(b, joint::Pelvis) - j.at(a, joint::Pelvis);
    d.y() = 0;
    const double v = d.norm() / ((b - a) / j.fps);
    INFO(id << " " << v << " m/s");
    CHECK(v > 0.7);
    CHECK(v < 2.0);
    speeds.push_back(v);
  }
  std::sort(speeds.begin(), speeds.end());
  const double median = speeds[speeds.size() / 2];
  CHECK(median > 1.0);
  CHECK(median < 2.0);
}

TEST_CASE("AMC and cgspeed BVH readings of the paper trials give the same postures, limb by limb",
          "[formats][real][alignment]") {
  // Bounds from the real data (gaitflow compare-formats --format bvh): with the thorax bone the
  // cgspeed conversion drops restored (nodes/bvh.cpp), eleven limbs agree to < 0.01 degrees and
  // the torso keeps a constant 0.32 degrees on average (1.08 at most in a trial): the ASF's
  // thorax and upperback bones differ that much, and the BVH does not carry the thorax's own
  // direction. Without the restoration the torso leaned 1.35 degrees on average, 3.65 at most.
  GAITFLOW_REQUIRE_DATA();
  const std::string dir = test::data_dir();
  int compared = 0;
  double torso_sum = 0, torso_max = 0;
  for (const std::string& id : paper_trials()) {
    const auto amc = find_trial(id, dir, Format::Amc), bvh = find_trial(id, dir, Format::Bvh);
    if (!amc || !bvh) continue;
    const FormatDifference d = compare_readings(load_joints(*amc), load_joints(*bvh));
    INFO(id);
    ++compared;
    for (const auto& l : d.limbs) {
      INFO(l.limb);
      if (l.limb == "torso") {
        torso_sum += l.mean_deg;
        torso_max = std::max(torso_max, l.mean_deg);
        CHECK(l.p95_deg < 1.5);
      } else {
        CHECK(l.max_deg < 0.01);
      }
    }
  }
  CHECK(compared == 19);  // SOURCES.md: MotionBuilder BVH for 19 paper trials (16_15, 16_31: Daz only)
  CHECK(torso_sum / compared < 0.5);
  CHECK(torso_max < 1.2);
}

TEST_CASE("AMC and C3D readings (02_01, 07_01): the anatomical joint centres remove most systematic angles",
          "[formats][real][alignment][c3d]") {
  // Bounds from the real data (gaitflow compare-formats --format c3d [--markers cmu]), systematic
  // angle (between the two readings' mean limb directions) averaged over the two trials:
  //   limb           CMU set (joints = markers)   CMU anatomical (nodes/c3d_joint_centres.hpp)
  //   neck           27.4                         10.3
  //   upper arms     13.0 / 12.0                  7.3 / 7.3
  //   thighs         9.0 / 8.9                    4.5 / 4.3
  //   all limbs, mean frame-by-frame angle  8.22  4.91
  // Every bound below fails with the old set (checked at the end).
  GAITFLOW_REQUIRE_DATA();
  const std::string dir = test::data_dir();
  const auto systematic = [&](const std::string& markers) {
    std::map<std::string, double> sys;
    double all = 0;
    int frames = 0;
    for (const char* id : {"02_01", "07_01"}) {
      TrialSpec c3d = locate_trial(id, dir, Format::C3d);
      c3d.markers = markers;
      const FormatDifference d = compare_readings(load_joints(locate_trial(id, dir, Format::Amc)), load_joints(c3d));
      for (const auto& l : d.limbs) sys[l.limb] += l.systematic_deg / 2;
      all += d.mean_deg * d.frames;
      frames += d.frames;
    }
    sys["all"] = all / frames;
    return sys;
  };
  const auto within = [](std::map<std::string, double> s) {
    return s["neck"] < 13 && s["left_arm"] < 9 && s["right_arm"] < 9 && s["left_thigh"] < 6 && s["right_thigh"] < 6 &&
           s["left_leg"] < 4 && s["right_leg"] < 4 && s["left_forearm"] < 4 && s["right_forearm"] < 4 &&
           s["torso"] < 3.5 && s["hip"] < 1 && s["all"] < 5.5;
  };
  const auto now = systematic("anatomical");  // the cross-format tools' default: CMU anatomical
  for (const auto& [limb, v] : now) UNSCOPED_INFO(limb << " " << v);
  CHECK(within(now));
  const auto old = systematic("");  // SPEC §1's CMU set, as ingest reads a C3D
  CHECK(!within(old));
  CHECK(old.at("neck") > 20);  // the head from the front head markers, the neck from the acromions
  CHECK(old.at("all") > 7.5);
}

TEST_CASE("format calibration: known offsets recovered, leave-one-subject-out, never from the tested subject",
          "[formats][real][calibration]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string dir = test::data_dir();
  const Joints amc07 = load_joints(locate_trial("07_01", dir, Format::Amc));
  // A second "format" made by hand: the AMC yawed by 90 degrees and moved (another lab frame),
  // with known joint offsets removed (in the frames apply_joint_offsets uses).
  JointOffsets known;
  for (int k = 0; k < kJoints; ++k) known.offset[k] = Eigen::Vector3d(0.01 * (k % 3), -0.02, 0.005 * (k % 2 ? 1 : -1));
  known.offset[joint::Pelvis].setZero();
  known.offset[joint::Neck].setZero();
  // The hips only apart (the pelvis, their mean, is the registration's anchor: a shift of it
  // would be a translation).
  known.offset[joint::LHip] = Eigen::Vector3d(0, 0, 0.01);
  known.offset[joint::RHip] = Eigen::Vector3d(0, 0, -0.01);
  JointOffsets minus = known;
  for (auto& v : minus.offset) v = -v;
  Joints other = amc07;
  const Eigen::Matrix3d yaw = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  for (int t = 0; t < other.frames(); ++t)
    for (int k = 0; k < kJoints; ++k)
      other.xyz.row(t).segment<3>(3 * k) = (yaw * amc07.at(t, k) + Eigen::Vector3d(3, 0, -1)).transpose();
  apply_joint_offsets(other, minus);
  const JointOffsets learned = learn_joint_offsets({{"07_01", "07", &amc07, &other}});
  for (int k = 0; k < kJoints; ++k) {
    INFO(kJointNames[k] << " learned " << learned.offset[k].transpose() << " known " << known.offset[k].transpose());
    CHECK((learned.offset[k] - known.offset[k]).norm() < 0.003);  // the frames move with the offsets: ~mm
  }

  // Real pairs: 02_01 and 07_01 (two subjects).
  const Joints amc02 = load_joints(locate_trial("02_01", dir, Format::Amc));
  TrialSpec s02 = locate_trial("02_01", dir, Format::C3d), s07 = locate_trial("07_01", dir, Format::C3d);
  s02.markers = s07.markers = "anatomical";  // as compare-formats and ingest-xformat read them
  const Joints c02 = load_joints(s02);
  const Joints c07 = load_joints(s07);
  const std::vector<PairedReading> pairs{{"02_01", "02", &amc02, &c02}, {"07_01", "07", &amc07, &c07}};
  const FormatCalibration cal = learn_format_calibration(pairs);
  REQUIRE(cal.without.size() == 2);
  // A reading of subject 07 gets the offsets learned from 02_01 alone, and the other way round;
  // never offsets that saw its own subject.
  const JointOffsets& for07 = offsets_for(cal, "07", "cal.json");
  const JointOffsets& for02 = offsets_for(cal, "02", "cal.json");
  REQUIRE(for07.trials == std::vector<std::string>{"02_01"});
  REQUIRE(for02.trials == std::vector<std::string>{"07_01"});
  const JointOffsets only02 = learn_joint_offsets({pairs[0]});
  for (int k = 0; k < kJoints; ++k) REQUIRE(for07.offset[k] == only02.offset[k]);
  REQUIRE((for07.offset[joint::Head] - cal.all.offset[joint::Head]).norm() > 1e-4);  // "all" saw 07_01
  REQUIRE(&offsets_for(cal, "05", "cal.json") == &cal.all);                           // a subject it never saw
  // Learned from 07_01 only: refused for subject 07's readings.
  const FormatCalibration only07 = learn_format_calibration({pairs[1]});
  REQUIRE(only07.without.empty());
  REQUIRE_THROWS_AS(offsets_for(only07, "07", "c.json"), UsageError);
  REQUIRE_THROWS_WITH(offsets_for(only07, "07", "c.json"), Catch::Matchers::Contains("learned from subject 07's trial 07_01"));
  // The file round-trips (6 decimals: micrometres).
  const FormatCalibration back = parse_format_calibration(format_calibration_json(cal), "x.json");
  REQUIRE(back.without.size() == 2);
  REQUIRE(back.without.at("07").trials == for07.trials);
  for (int k = 0; k < kJoints; ++k) REQUIRE((back.without.at("07").offset[k] - for07.offset[k]).norm() < 1e-5);
  REQUIRE_THROWS_AS(parse_format_calibration(R"({"format_calibration": "c3d"})", "bad.json"), InputError);

  // The commands: written by compare-formats, refused by ingest-xformat when a tested subject is
  // the only one it was learned from (exit 2), applied leave-one-subject-out otherwise.
  test::TempDir tmp;
  REQUIRE(test::run_cli("compare-formats --data '" + dir + "' --trials 07_01 --format c3d --write-calibration " +
                        (tmp / "c07.json")) == 0);
  REQUIRE(parse_format_calibration(test::slurp(tmp / "c07.json"), "c07.json").all.trials ==
          std::vector<std::string>{"07_01"});
  std::ofstream(tmp / "c.json") << format_calibration_json(cal);
  REQUIRE(test::ingest(tmp / "s.h5", "02_01,07_01") == 0);
  REQUIRE(test::run_cli("ingest-xformat --store " + (tmp / "s.h5") + " --data '" + dir + "' --formats c3d --format-calibration " +
                        (tmp / "c07.json"), tmp / "x.log") == 2);
  REQUIRE(test::slurp(tmp / "x.log").find("learned from subject 07's trial 07_01") != std::string::npos);
  REQUIRE(test::run_cli("ingest-xformat --store " + (tmp / "s.h5") + " --data '" + dir +
                        "' --formats c3d --format-calibration " + (tmp / "c.json")) == 0);
  REQUIRE(Store::open_read(tmp / "s.h5").read_attr_string("/xformat", "format_calibration") == tmp / "c.json");
}
