// `gaitflow export --format trc|mot`: OpenSim's marker (TRC) and motion (MOT) files per trial.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/body_model.hpp"
#include "nodes/joint_angles.hpp"
#include "nodes/postures.hpp"
#include "pipelines/export.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace {

/// A trial's joints (and feet where stored) and rate from the store.
Joints stored_joints(const Store& s, const std::string& trial) {
  const std::string g = "/trials/" + trial;
  if (!s.exists(g + "/joints")) throw UsageError("--trials: " + s.path() + " has no trial " + trial);
  Joints j;
  const auto x = s.read_f64(g + "/joints");
  j.xyz = Eigen::Map<const RowMatrix>(x.data.data(), static_cast<Eigen::Index>(x.shape.at(0)), 3 * kJoints);
  j.fps = s.read_attr_double(g, "fps");
  if (s.exists(g + "/feet")) {
    const auto f = s.read_f64(g + "/feet");
    if (f.data.size() == static_cast<std::size_t>(j.xyz.rows()) * 12)
      j.feet = Eigen::Map<const RowMatrix>(f.data.data(), j.xyz.rows(), 12);
  }
  return j;
}

std::vector<std::string> trials_of(const Store& s, const std::vector<std::string>& trials) {
  if (!trials.empty()) return trials;
  if (!s.exists("/trials")) throw UsageError(s.path() + " has no /trials");
  return s.list("/trials");
}

std::ofstream open_out(const fs::path& file) {
  std::ofstream f(file);
  if (!f) throw DataError("cannot write " + file.string());
  f.precision(std::numeric_limits<double>::max_digits10);  // every number round-trips exactly
  return f;
}

/// A value, or an empty field (TRC) / NaN (MOT) where it is missing.
void put(std::ofstream& f, double v, bool empty_if_nan) {
  if (std::isfinite(v)) f << v;
  else if (!empty_if_nan) f << "NaN";
}

}  // namespace

std::vector<std::string> export_trc(const std::string& store, const std::vector<std::string>& trials,
                                    const std::string& dir) {
  const Store s = Store::open_read(store);
  fs::create_directories(dir);
  std::vector<std::string> out;
  for (const std::string& t : trials_of(s, trials)) {
    const Joints j = stored_joints(s, t);
    std::vector<std::string> names(kJointNames.begin(), kJointNames.end());
    const bool feet = j.feet.rows() == j.xyz.rows();
    if (feet) names.insert(names.end(), {"left_heel", "left_toe", "right_heel", "right_toe"});
    const fs::path file = fs::path(dir) / (t + ".trc");
    std::ofstream f = open_out(file);
    const int T = j.frames();
    f << "PathFileType\t4\t(X/Y/Z)\t" << file.filename().string() << "\n";
    f << "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n";
    f << j.fps << "\t" << j.fps << "\t" << T << "\t" << names.size() << "\tm\t" << j.fps << "\t1\t" << T << "\n";
    f << "Frame#\tTime";
    for (const auto& n : names) f << "\t" << n << "\t\t";
    f << "\n\t";
    for (std::size_t k = 0; k < names.size(); ++k) f << "\tX" << k + 1 << "\tY" << k + 1 << "\tZ" << k + 1;
    f << "\n\n";
    for (int r = 0; r < T; ++r) {
      f << r + 1 << "\t" << r / j.fps;
      for (int c = 0; c < 3 * kJoints; ++c) f << "\t", put(f, j.xyz(r, c), true);
      if (feet)
        for (int c = 0; c < 12; ++c) f << "\t", put(f, j.feet(r, c), true);
      f << "\n";
    }
    out.push_back(file.string());
  }
  return out;
}

std::vector<std::string> export_mot(const std::string& store, const std::vector<std::string>& trials,
                                    const std::string& dir) {
  const Store s = Store::open_read(store);
  fs::create_directories(dir);
  std::vector<std::string> out;
  for (const std::string& t : trials_of(s, trials)) {
    const Joints j = stored_joints(s, t);
    const int T = j.frames();
    if (T < 2) throw DataError("trial " + t + " has " + std::to_string(T) + " frames: no motion to export");
    Eigen::Matrix3d axes = world_frame();
    if (!heading_frame(j, 0, T - 1, axes)) axes = Eigen::Matrix3d{{1, 0, 0}, {0, 0, -1}, {0, 1, 0}};
    const RowMatrix a = sagittal_angles(j, 0, T - 1, axes);
    const bool ankle = j.feet.rows() == j.xyz.rows();
    const int cols = ankle ? kJointAngles : angle::LAnkle;
    const fs::path file = fs::path(dir) / (t + ".mot");
    std::ofstream f = open_out(file);
    f << t << "\nversion=1\nnRows=" << T << "\nnColumns=" << cols + 1 << "\ninDegrees=yes\nendheader\ntime";
    for (int k = 0; k < cols; ++k) f << "\t" << kJointAngleNames[k];
    f << "\n";
    for (int r = 0; r < T; ++r) {
      f << r / j.fps;
      for (int k = 0; k < cols; ++k) f << "\t", put(f, a(r, k), false);
      f << "\n";
    }
    out.push_back(file.string());
  }
  return out;
}

}  // namespace gaitflow
