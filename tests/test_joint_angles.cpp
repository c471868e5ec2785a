// Sagittal joint angles (nodes/joint_angles.hpp), the angles stage (`gaitflow angles`) on the
// paper set, and the OpenSim TRC / MOT exports read back.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "engine/store.hpp"
#include "nodes/body_model.hpp"
#include "nodes/joint_angles.hpp"
#include "nodes/postures.hpp"
#include "pipelines/angles.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// One frame of a walker heading along `fwd` (horizontal unit), Y up: trunk upright, thighs at
/// `hip` degrees of flexion, knees at `knee` degrees, feet at `ankle` degrees of dorsiflexion.
Joints walker(const Eigen::Vector3d& fwd, double hip, double knee, double ankle, int frames = 3) {
  const Eigen::Vector3d up = Eigen::Vector3d::UnitY(), left = up.cross(fwd);
  // A direction in the sagittal plane at `deg` from straight down, rotating towards forward.
  const auto down_at = [&](double deg) {
    const double r = deg * kPi / 180;
    return Eigen::Vector3d(std::sin(r) * fwd - std::cos(r) * up);
  };
  Joints j;
  j.xyz.setZero(frames, 3 * kJoints);
  j.feet.setZero(frames, 12);
  for (int f = 0; f < frames; ++f) {
    const Eigen::Vector3d base = 0.5 * f * fwd + Eigen::Vector3d(0.3, 0.9, -1.0);  // travels forward
    for (int s = 0; s < 2; ++s) {
      const Eigen::Vector3d hipc = base + (s == 0 ? 0.1 : -0.1) * left;
      const Eigen::Vector3d kneec = hipc + 0.45 * down_at(hip);
      const Eigen::Vector3d anklec = kneec + 0.42 * down_at(hip - knee);  // flexion folds the shank back
      const Eigen::Vector3d heel = anklec - 0.05 * down_at(hip - knee + 90 - ankle);
      const Eigen::Vector3d toe = heel + 0.2 * down_at(hip - knee + 90 + ankle);
      const int hj = s == 0 ? joint::LHip : joint::RHip, kj = s == 0 ? joint::LKnee : joint::RKnee,
                aj = s == 0 ? joint::LAnkle : joint::RAnkle;
      j.xyz.row(f).segment<3>(3 * hj) = hipc.transpose();
      j.xyz.row(f).segment<3>(3 * kj) = kneec.transpose();
      j.xyz.row(f).segment<3>(3 * aj) = anklec.transpose();
      j.feet.row(f).segment<3>(6 * s) = heel.transpose();
      j.feet.row(f).segment<3>(6 * s + 3) = toe.transpose();
    }
    for (int s = 0; s < 2; ++s) {
      const int sj = s == 0 ? joint::LShoulder : joint::RShoulder;
      j.xyz.row(f).segment<3>(3 * sj) = (base + 0.5 * up + (s == 0 ? 0.2 : -0.2) * left).transpose();
    }
  }
  complete_derived_joints(j);
  return j;
}

RowMatrix angles_of(const Joints& j) {
  Eigen::Matrix3d axes;
  REQUIRE(heading_frame(j, 0, j.frames() - 1, axes));
  return sagittal_angles(j, 0, j.frames() - 1, axes);
}

/// Bit for bit, NaNs included (the ankle columns of trials without feet).
bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

std::vector<std::string> fields(const std::string& line) {
  std::vector<std::string> out;
  std::string f;
  std::istringstream in(line);
  while (std::getline(in, f, '\t')) out.push_back(f);
  if (!line.empty() && line.back() == '\t') out.emplace_back();
  return out;
}

}  // namespace

TEST_CASE("knee angle of a straight and a bent leg: exact", "[angles]") {
  const Eigen::Vector3d x = Eigen::Vector3d::UnitX();
  REQUIRE(knee_flexion_deg(-x.cross(x) + Eigen::Vector3d(0, -0.4, 0), Eigen::Vector3d(0, -0.4, 0), x,
                           Eigen::Vector3d::UnitY()) == 0.0);  // straight: exactly 0
  // Thigh straight down, shank straight back: 90; shank forward of the thigh's line: -30.
  REQUIRE(knee_flexion_deg({0, -0.4, 0}, {-0.3, 0, 0}, x, Eigen::Vector3d::UnitY()) == Approx(90).margin(1e-12));
  REQUIRE(knee_flexion_deg({0, -0.4, 0}, {0.2, -0.2 * std::sqrt(3.0), 0}, x, Eigen::Vector3d::UnitY()) ==
          Approx(-30).margin(1e-12));
  // Whole walkers in any heading, with lateral components in the segments that the sagittal
  // projection removes: hip, knee and ankle read back.
  for (const Eigen::Vector3d fwd : {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 0, -1),
                                    Eigen::Vector3d(std::cos(2.0), 0, std::sin(2.0))})
    for (const auto& [hip, knee, ankle] : std::vector<std::array<double, 3>>{{0, 0, 0}, {25, 60, 10}, {-15, 5, -20}}) {
      INFO("heading " << fwd.transpose() << " hip " << hip << " knee " << knee << " ankle " << ankle);
      const RowMatrix a = angles_of(walker(fwd, hip, knee, ankle));
      for (int f = 0; f < a.rows(); ++f)
        for (int s = 0; s < 2; ++s) {
          REQUIRE(a(f, angle::LHip + s) == Approx(hip).margin(1e-9));
          REQUIRE(a(f, angle::LKnee + s) == Approx(knee).margin(1e-9));
          REQUIRE(a(f, angle::LAnkle + s) == Approx(ankle).margin(1e-9));
        }
    }
  // Without feet: the ankle columns are NaN, the others unchanged.
  Joints nofeet = walker(Eigen::Vector3d::UnitX(), 25, 60, 10);
  nofeet.feet.resize(0, 0);
  const RowMatrix a = angles_of(nofeet);
  REQUIRE(std::isnan(a(0, angle::LAnkle)));
  REQUIRE(a(0, angle::RKnee) == Approx(60).margin(1e-9));
}

TEST_CASE("gaitflow angles on the paper set: stored, physiological, read back as computed", "[angles][data]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string store = dir / "paper.h5";
  copy_store(test::paper_store(), store);
  const std::string log = dir / "angles.log";
  // The scope-all sync stored without its distance matrix (sync --distances none) serves the
  // angles: they reuse it rather than recompute it with the matrix (issue 21, item 7).
  REQUIRE(test::run_cli("sync --store " + store + " --scope all --distances none --threads 2") == 0);
  REQUIRE(test::run_cli("angles --store " + store + " --compare 35,39 --threads 2", log) == 0);
  {
    const Store s = Store::open_read(store);
    const auto syncs = s.list("/sync");
    REQUIRE(syncs.size() == 1);
    std::vector<std::string> groups{"/sync/" + syncs[0]};
    for (const auto& n : s.list(groups[0]))
      if (s.is_group(groups[0] + "/" + n)) groups.push_back(groups[0] + "/" + n);
    for (const auto& g : groups) CHECK(!s.exists(g + "/distance"));
  }
  const std::string text = test::slurp(log);
  INFO(text);
  REQUIRE(text.find("where subjects 35 and 39 differ most") != std::string::npos);
  const Store s = Store::open_read(store);
  const auto keys = s.list("/angles");
  REQUIRE(keys.size() == 1);
  REQUIRE(s.stale_reason("/angles/" + keys[0]).empty());
  const AnglesResult r = read_angles(s, keys[0]);
  const bool feet = s.exists("/trials/35_01/feet");
  const std::size_t N = r.cycles.size();
  REQUIRE(N == 124);  // every kept cycle of the paper set
  REQUIRE(r.angles.size() == N * kJointAngles * static_cast<std::size_t>(r.F));
  // Physiological: the swing peak of knee flexion and the hip's range of motion, per subject.
  // Normal adult gait: peak knee flexion ~60-65 deg, hip ROM ~40-45 deg (e.g. Perry & Burnfield
  // 2010). Measured on the paper set: subject 35 (48 cycles) 71.9 +- 3.4 deg and 45.8 / 43.4 deg;
  // every subject 63-76 deg and 43-70 deg (the CMU skeletons' knees never straighten fully:
  // the curves' minimum is ~10-15 deg, which the peak carries).
  for (const SubjectAngles& sa : r.summary) {
    INFO("subject " << sa.subject);
    REQUIRE(sa.peak_knee_mean > 55);
    REQUIRE(sa.peak_knee_mean < 85);
    REQUIRE(sa.rom_mean[angle::LHip] > 35);
    REQUIRE(sa.rom_mean[angle::LHip] < 75);
    // Ankles exactly where ingest stored the feet (/trials/<t>/feet, issue 21 item 1); normal
    // adult ankle ROM in walking is ~25-30 deg (Perry & Burnfield 2010).
    REQUIRE(sa.has_ankle == feet);
    if (sa.has_ankle) {
      REQUIRE(sa.rom_mean[angle::LAnkle] > 10);
      REQUIRE(sa.rom_mean[angle::LAnkle] < 60);
    }
  }
  const auto s35 = std::find_if(r.summary.begin(), r.summary.end(), [](const SubjectAngles& a) { return a.subject == 35; });
  REQUIRE(s35 != r.summary.end());
  REQUIRE(s35->rom_mean[angle::LHip] == Approx(45.8).margin(0.1));
  REQUIRE(s35->peak_knee_mean == Approx(71.9).margin(0.1));
  // The knee curve has its swing peak where the leg swings: the mean left knee of subject 35
  // peaks in the first half of the cycle (cycles start near left toe-off), the right in the second.
  const std::size_t i35 = static_cast<std::size_t>(s35 - r.summary.begin());
  const auto peak_at = [&](int k) {
    const double* m = &r.mean[(i35 * kJointAngles + k) * r.F];
    return static_cast<int>(std::max_element(m, m + r.F) - m);
  };
  REQUIRE(peak_at(angle::LKnee) < r.F / 2);
  REQUIRE(peak_at(angle::RKnee) > r.F / 2);
  // A second run (1 thread) reuses the stored result and prints the same table (the stage is
  // serial; the sync it reads is deterministic whatever the threads, tests/test_sync.cpp).
  REQUIRE(test::run_cli("angles --store " + store + " --compare 35,39 --threads 1", dir / "again.log") == 0);
  REQUIRE(test::slurp(dir / "again.log") == text);
  REQUIRE(same_bits(Store::open_read(store).read_f64("/angles/" + keys[0] + "/mean").data, r.mean));
  // (The figure, plot.py's joint_angles, is drawn from `gaitflow paper`'s store in test_plot.)
  // Errors: a subject not in the set (exit 3), a scope other than all (exit 2).
  REQUIRE(test::run_cli("angles --store " + store + " --compare 35,98") == 3);
  REQUIRE(test::run_cli("angles --store " + store + " --scope subject") == 2);
}

TEST_CASE("OpenSim TRC and MOT exports read back", "[angles][export][data]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string store = dir / "two.h5";  // two trials: cheaper than the paper set
  REQUIRE(test::ingest(store, "07_01,35_01") == 0);
  REQUIRE(test::run_cli("export --store " + store + " --format trc --trials 07_01,35_01 --out " + (dir / "os")) == 0);
  REQUIRE(test::run_cli("export --store " + store + " --format mot --trials 07_01 --out " + (dir / "os")) == 0);
  const Store s = Store::open_read(store);
  const auto x = s.read_f64("/trials/07_01/joints");
  const double fps = s.read_attr_double("/trials/07_01", "fps");
  const std::size_t T = x.shape.at(0);
  const bool feet = s.exists("/trials/07_01/feet");  // heels and toes: 4 more markers, 2 more angles
  const std::size_t markers = feet ? 19 : 15, angles = feet ? 6 : 4;
  const std::vector<double> fxyz = feet ? s.read_f64("/trials/07_01/feet").data : std::vector<double>{};
  {  // TRC: OpenSim's header, then every joint coordinate exactly as stored
    std::ifstream in(dir / "os/07_01.trc");
    std::string line;
    std::getline(in, line);
    REQUIRE(fields(line) == std::vector<std::string>{"PathFileType", "4", "(X/Y/Z)", "07_01.trc"});
    std::getline(in, line);
    REQUIRE(fields(line) == std::vector<std::string>{"DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
                                                     "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"});
    std::getline(in, line);
    const auto h = fields(line);
    REQUIRE(h.size() == 8);
    REQUIRE(std::stod(h[0]) == fps);
    REQUIRE(std::stoul(h[2]) == T);
    REQUIRE(h[3] == std::to_string(markers));
    REQUIRE(h[4] == "m");
    std::getline(in, line);
    const auto names = fields(line);
    REQUIRE(names.size() == 2 + 3 * markers);
    REQUIRE(names[2] == "pelvis");
    REQUIRE(names[2 + 3 * 14] == "right_ankle");
    std::getline(in, line);
    REQUIRE(fields(line)[2] == "X1");
    std::getline(in, line);
    REQUIRE(line.empty());
    std::size_t rows = 0;
    while (std::getline(in, line)) {
      const auto v = fields(line);
      REQUIRE(v.size() == 2 + 3 * markers);
      REQUIRE(std::stoul(v[0]) == rows + 1);
      REQUIRE(std::stod(v[1]) == Approx(static_cast<double>(rows) / fps).margin(1e-12));
      for (std::size_t c = 0; c < 45; ++c) REQUIRE(std::stod(v[2 + c]) == x.data[rows * 45 + c]);  // exact
      for (std::size_t c = 0; c < 3 * markers - 45; ++c) REQUIRE(std::stod(v[47 + c]) == fxyz[rows * 12 + c]);
      ++rows;
    }
    REQUIRE(rows == T);
  }
  {  // MOT: OpenSim's header, then the per-frame sagittal angles of the stored joints, exactly
    std::ifstream in(dir / "os/07_01.mot");
    std::vector<std::string> head(7);
    for (auto& l : head) std::getline(in, l);
    REQUIRE(head[0] == "07_01");
    REQUIRE(head[1] == "version=1");
    REQUIRE(head[2] == "nRows=" + std::to_string(T));
    REQUIRE(head[3] == "nColumns=" + std::to_string(angles + 1));
    REQUIRE(head[4] == "inDegrees=yes");
    REQUIRE(head[5] == "endheader");
    std::vector<std::string> cols{"time"};
    for (std::size_t k = 0; k < angles; ++k) cols.emplace_back(kJointAngleNames[k]);
    REQUIRE(fields(head[6]) == cols);
    Joints j;
    j.xyz = Eigen::Map<const RowMatrix>(x.data.data(), static_cast<Eigen::Index>(T), 45);
    j.fps = fps;
    if (feet) j.feet = Eigen::Map<const RowMatrix>(fxyz.data(), static_cast<Eigen::Index>(T), 12);
    Eigen::Matrix3d axes;
    REQUIRE(heading_frame(j, 0, static_cast<int>(T) - 1, axes));
    const RowMatrix a = sagittal_angles(j, 0, static_cast<int>(T) - 1, axes);
    std::string line;
    std::size_t rows = 0;
    double knee_max = -1e9;
    while (std::getline(in, line)) {
      const auto v = fields(line);
      REQUIRE(v.size() == angles + 1);
      for (int k = 0; k < static_cast<int>(angles); ++k) REQUIRE(std::stod(v[static_cast<std::size_t>(k) + 1]) == a(static_cast<Eigen::Index>(rows), k));
      knee_max = std::max(knee_max, std::stod(v[3]));
      ++rows;
    }
    REQUIRE(rows == T);
    REQUIRE(knee_max > 50);  // a walking trial's swing
    REQUIRE(knee_max < 85);
  }
  REQUIRE(test::run_cli("export --store " + store + " --format mot --trials 99_99 --out " + (dir / "x")) == 2);
  REQUIRE(test::run_cli("export --store " + store + " --format trc --raw --out " + (dir / "x")) == 2);
}
