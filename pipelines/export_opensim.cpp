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
#include "pipelines/stages.hpp"
#include "pipelines/export.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace {

/// Opens the store and the output directory, then writes one file per trial (`trials`, empty =
/// all) with `write(joints, file)`; returns the files.
template <class Write>
std::vector<std::string> per_trial(const std::string& store, const std::vector<std::string>& trials,
                                   const std::string& dir, const std::string& ext, Write write) {
  const Store s = Store::open_read(store);
  std::vector<std::string> list = trials;
  if (list.empty()) {
    if (!s.exists("/trials")) throw UsageError(s.path() + " has no /trials");
    list = s.list("/trials");
  }
  for (const std::string& t : list)
    if (!s.exists("/trials/" + t + "/joints")) throw UsageError("--trials: " + s.path() + " has no trial " + t);
  fs::create_directories(dir);
  std::vector<std::string> out;
  for (const std::string& t : list) {
    const fs::path file = fs::path(dir) / (t + ext);
    write(t, read_trial_joints(s, t), file);
    out.push_back(file.string());
  }
  return out;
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
  return per_trial(store, trials, dir, ".trc", [](const std::string&, const Joints& j, const fs::path& file) {
    std::vector<std::string> names(kJointNames.begin(), kJointNames.end());
    const bool feet = j.feet.rows() == j.xyz.rows();
    if (feet) names.insert(names.end(), {"left_heel", "left_toe", "right_heel", "right_toe"});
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
  });
}

std::vector<std::string> export_mot(const std::string& store, const std::vector<std::string>& trials,
                                    const std::string& dir) {
  return per_trial(store, trials, dir, ".mot", [](const std::string& t, const Joints& j, const fs::path& file) {
    const int T = j.frames();
    if (T < 2) throw DataError("trial " + t + " has " + std::to_string(T) + " frames: no motion to export");
    const RowMatrix a = sagittal_angles(j, 0, T - 1, sagittal_axes(j, 0, T - 1));
    const bool ankle = j.feet.rows() == j.xyz.rows();
    const int cols = ankle ? kJointAngles : angle::LAnkle;
    std::ofstream f = open_out(file);
    f << t << "\nversion=1\nnRows=" << T << "\nnColumns=" << cols + 1 << "\ninDegrees=yes\nendheader\ntime";
    for (int k = 0; k < cols; ++k) f << "\t" << kJointAngleNames[k];
    f << "\n";
    for (int r = 0; r < T; ++r) {
      f << r / j.fps;
      for (int k = 0; k < cols; ++k) f << "\t", put(f, a(r, k), false);
      f << "\n";
    }
  });
}

}  // namespace gaitflow
