// C3D reader: the real CMU files (frames, rate, units, up axis, handedness, walking speed),
// synthetic files written here (float / int16 data, Intel / DEC / MIPS encodings, invalid
// points, analog samples, units) and malformed inputs.
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/body_model.hpp"
#include "nodes/c3d.hpp"
#include "nodes/c3d_joint_centres.hpp"
#include "nodes/c3d_markers.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
using Catch::Matchers::Contains;

namespace {

std::string c3d_path(const std::string& trial) {
  return test::data_dir() + "/c3d/" + trial.substr(0, 2) + "/" + trial + ".c3d";
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void write_bytes(const std::string& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; }

/// Horizontal pelvis speed over the trial (first and last finite frames), m/s.
double walking_speed(const Joints& j) {
  int a = 0, b = j.frames() - 1;
  while (a < b && !j.at(a, joint::Pelvis).allFinite()) ++a;
  while (b > a && !j.at(b, joint::Pelvis).allFinite()) --b;
  const Eigen::Vector3d d = j.at(b, joint::Pelvis) - j.at(a, joint::Pelvis);
  return std::hypot(d.x(), d.z()) / ((b - a) / j.fps);
}

// ---- a small C3D writer for synthetic files ------------------------------------------------

constexpr std::array<const char*, 18> kMarkers{"LFHD", "RFHD", "LSHO", "RSHO", "LELB", "RELB", "LWRA", "LWRB", "RWRA",
                                               "RWRB", "LFWT", "LBWT", "RFWT", "RBWT", "LKNE", "RKNE", "LANK", "RANK"};

enum class Proc : std::uint8_t { Intel = 84, Dec = 85, Mips = 86 };

struct Synth {
  Proc proc = Proc::Intel;
  float scale = -0.1f;  // negative: float data; positive: int16 * scale
  std::string units = "mm";
  std::string y_screen = "+Z";
  float rate = 120.0f;           // POINT:RATE and the header's rate
  int analog_per_frame = 0;      // analog samples after each frame's points
  bool analog_in_header = true;  // false: header word 3 = 0, only ANALOG:USED/RATE tell
  std::vector<std::string> labels;
  int first_frame = 1;
  /// EVENT group (written when not empty): context, label, time (minutes, seconds).
  struct Event {
    std::string context, label;
    float minutes = 0, seconds = 0;
  };
  std::vector<Event> events;
  /// data[frame][point] = x, y, z, residual (lab units)
  std::vector<std::vector<std::array<float, 4>>> data;
};

/// Bytes of a 32-bit float in the given processor's format. DEC (VAX F) = IEEE * 4 with the
/// two 16-bit halves swapped (checked against the known VAX encoding of 1.0 in a test).
std::array<std::uint8_t, 4> float_bytes(float v, Proc p) {
  const float w = p == Proc::Dec ? v * 4.0f : v;
  const auto u = std::bit_cast<std::uint32_t>(w);
  const std::array<std::uint8_t, 4> le{static_cast<std::uint8_t>(u), static_cast<std::uint8_t>(u >> 8),
                                       static_cast<std::uint8_t>(u >> 16), static_cast<std::uint8_t>(u >> 24)};
  if (p == Proc::Mips) return {le[3], le[2], le[1], le[0]};
  if (p == Proc::Dec) return {le[2], le[3], le[0], le[1]};
  return le;
}

struct Writer {
  Proc proc;
  std::string out;
  void u8(int v) { out.push_back(static_cast<char>(static_cast<std::uint8_t>(v))); }
  void i16(int v) {
    const auto u = static_cast<std::uint16_t>(static_cast<std::int16_t>(v));
    if (proc == Proc::Mips) {
      u8(u >> 8);
      u8(u & 0xff);
    } else {
      u8(u & 0xff);
      u8(u >> 8);
    }
  }
  void f32(float v) {
    for (std::uint8_t b : float_bytes(v, proc)) u8(b);
  }
  void str(const std::string& s) { out += s; }
  void pad_to_block() { out.resize((out.size() + 511) / 512 * 512, '\0'); }
};

/// Parameter records: groups POINT (1) and ANALOG (2).
std::string parameter_records(const Synth& s, int data_start) {
  Writer w{s.proc, {}};
  const auto group = [&](int id, const std::string& name) {
    w.u8(static_cast<int>(name.size()));
    w.u8(-id);
    w.str(name);
    w.i16(3);  // offset: itself (2) + description length byte (1)
    w.u8(0);
  };
  // A parameter: type (-1 char, 2 int16, 4 float), dims, raw data bytes (already encoded).
  const auto param = [&](int gid, const std::string& name, int type, const std::vector<int>& dims,
                         const std::string& data) {
    w.u8(static_cast<int>(name.size()));
    w.u8(gid);
    w.str(name);
    w.i16(2 + 2 + static_cast<int>(dims.size()) + static_cast<int>(data.size()) + 1);
    w.u8(type);
    w.u8(static_cast<int>(dims.size()));
    for (int d : dims) w.u8(d);
    w.str(data);
    w.u8(0);  // description length
  };
  const auto i16_data = [&](int v) {
    Writer d{s.proc, {}};
    d.i16(v);
    return d.out;
  };
  const auto f32_data = [&](float v) {
    Writer d{s.proc, {}};
    d.f32(v);
    return d.out;
  };
  group(1, "POINT");
  group(2, "ANALOG");
  if (!s.events.empty()) {
    group(3, "EVENT");
    const int n = static_cast<int>(s.events.size());
    param(3, "USED", 2, {}, i16_data(n));
    std::string ctx, lab, times;
    for (const auto& e : s.events) {
      ctx += e.context + std::string(16 - e.context.size(), ' ');
      lab += e.label + std::string(16 - e.label.size(), ' ');
      times += f32_data(e.minutes) + f32_data(e.seconds);
    }
    param(3, "CONTEXTS", -1, {16, n}, ctx);
    param(3, "LABELS", -1, {16, n}, lab);
    param(3, "TIMES", 4, {2, n}, times);
  }
  param(1, "USED", 2, {}, i16_data(static_cast<int>(s.labels.size())));
  param(1, "SCALE", 4, {}, f32_data(s.scale));
  param(1, "RATE", 4, {}, f32_data(s.rate));
  param(1, "DATA_START", 2, {}, i16_data(data_start));
  param(1, "UNITS", -1, {static_cast<int>(s.units.size())}, s.units);
  param(1, "Y_SCREEN", -1, {static_cast<int>(s.y_screen.size())}, s.y_screen);
  std::string labels;
  for (const std::string& l : s.labels) labels += l + std::string(16 - l.size(), ' ');
  param(1, "LABELS", -1, {16, static_cast<int>(s.labels.size())}, labels);
  param(2, "USED", 2, {}, i16_data(s.analog_per_frame > 0 ? 1 : 0));
  param(2, "RATE", 4, {}, f32_data(s.rate * static_cast<float>(std::max(1, s.analog_per_frame))));
  w.u8(0);  // name length 0: end of the records
  w.u8(0);
  return w.out;
}

std::string encode(const Synth& s) {
  const std::string records = parameter_records(s, 0);  // size only
  const int param_blocks = static_cast<int>((4 + records.size() + 511) / 512);
  const int data_start = 2 + param_blocks;
  Writer w{s.proc, {}};
  // Header (block 1).
  w.u8(2);
  w.u8(0x50);
  w.i16(static_cast<int>(s.labels.size()));
  w.i16(s.analog_in_header ? s.analog_per_frame : 0);
  w.i16(s.first_frame);                                             // first frame
  w.i16(s.first_frame - 1 + static_cast<int>(s.data.size()));  // last frame
  w.i16(0);                                // max interpolation gap
  w.f32(s.scale);
  w.i16(data_start);
  w.i16(s.analog_per_frame);
  w.f32(s.rate);
  w.pad_to_block();
  // Parameter section (blocks 2..).
  w.u8(1);
  w.u8(0x50);
  w.u8(param_blocks);
  w.u8(static_cast<int>(s.proc));
  w.str(parameter_records(s, data_start));
  w.pad_to_block();
  // Point data.
  const bool is_float = s.scale < 0;
  for (const auto& frame : s.data) {
    for (const auto& p : frame)
      for (int c = 0; c < 4; ++c) {
        const float v = p[static_cast<std::size_t>(c)];
        if (is_float) w.f32(v);
        else w.i16(c == 3 ? static_cast<int>(v) : static_cast<int>(std::lround(v / s.scale)));
      }
    for (int a = 0; a < s.analog_per_frame; ++a) {
      if (is_float) w.f32(12345.0f);
      else w.i16(-32000);
    }
  }
  w.pad_to_block();
  return w.out;
}

/// Synthetic marker k of frame f, Z-up lab in mm: x = 100 k + 10 f, y = 50 + k, z = 1000 + k.
std::array<float, 4> synth_marker(int k, int f) {
  return {static_cast<float>(100 * k + 10 * f), static_cast<float>(50 + k), static_cast<float>(1000 + k), 2.0f};
}

Synth synth(int frames = 3) {
  Synth s;
  for (const char* m : kMarkers) s.labels.push_back(std::string("sub:") + m);
  s.labels.push_back("sub:EXTRA");
  for (int f = 0; f < frames; ++f) {
    std::vector<std::array<float, 4>> fr;
    for (int k = 0; k < static_cast<int>(s.labels.size()); ++k) fr.push_back(synth_marker(k, f));
    s.data.push_back(fr);
  }
  return s;
}

/// Expected Y-up position in metres of synthetic marker k at frame f: (x, z, -y) / 1000.
Eigen::Vector3d synth_yup(int k, int f) {
  const auto m = synth_marker(k, f);
  return Eigen::Vector3d(m[0], m[2], -m[1]) / 1000.0;
}

Joints load_synth(const test::TempDir& dir, const Synth& s, const std::string& name) {
  const std::string p = dir / name;
  write_bytes(p, encode(s));
  return load_c3d(p);
}

void require_input_error(const std::string& path, const std::vector<std::string>& needles = {}) {
  INFO("file " << path);
  REQUIRE_THROWS_AS(load_c3d(path), InputError);
  REQUIRE_THROWS_WITH(load_c3d(path), Contains(path));
  for (const std::string& n : needles) REQUIRE_THROWS_WITH(load_c3d(path), Contains(n));
}

}  // namespace

// ---- real data ---------------------------------------------------------------------------

TEST_CASE("07_01.c3d: 316 frames at 120 fps, joints finite", "[c3d][data]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_c3d(c3d_path("07_01"));
  REQUIRE(j.frames() == 316);  // header frames 235..550, as the AMC's 316
  REQUIRE(j.xyz.cols() == 3 * kJoints);
  REQUIRE(j.fps == 120.0);
  int finite = 0;
  for (int f = 0; f < j.frames(); ++f) finite += j.xyz.row(f).allFinite() ? 1 : 0;
  REQUIRE(finite >= 0.95 * j.frames());  // measured: all 316 (no invalid marker in the file)
}

TEST_CASE("07_01.c3d: Z-up lab rotated to Y-up, metres, not mirrored", "[c3d][data]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_c3d(c3d_path("07_01"));
  double head_y = 0, ankle_y = 0, hip_width = 0;
  int n = 0;
  for (int f = 0; f < j.frames(); ++f) {
    if (!j.xyz.row(f).allFinite()) continue;
    const Eigen::Vector3d head = j.at(f, joint::Head);
    // Y is the vertical: the head's Y is its largest coordinate and the highest of all joints.
    REQUIRE(head.y() > std::abs(head.z()));
    for (int k = 0; k < kJoints; ++k)
      if (k != joint::Head) REQUIRE(j.at(f, k).y() < head.y());
    head_y += head.y();
    ankle_y += 0.5 * (j.at(f, joint::LAnkle).y() + j.at(f, joint::RAnkle).y());
    hip_width += (j.at(f, joint::LHip) - j.at(f, joint::RHip)).norm();
    ++n;
  }
  head_y /= n;
  ankle_y /= n;
  hip_width /= n;
  REQUIRE(head_y > 1.5);  // measured 1.60 m (forehead markers)
  REQUIRE(head_y < 1.9);
  REQUIRE(ankle_y > 0.0);  // measured 0.10 m: the floor is y = 0
  REQUIRE(ankle_y < 0.2);
  REQUIRE(hip_width > 0.12);  // measured 0.198 m: mm were scaled to metres
  REQUIRE(hip_width < 0.35);
  // A rotation, not a mirror: walking forward with Y up, the left hip is on the left, i.e.
  // (forward x up) . (left - right) < 0 since forward x up points to the subject's right.
  const Eigen::Vector3d fwd = j.at(j.frames() - 1, joint::Pelvis) - j.at(0, joint::Pelvis);
  const Eigen::Vector3d right = Eigen::Vector3d(fwd.x(), 0, fwd.z()).cross(Eigen::Vector3d::UnitY());
  for (int f = 0; f < j.frames(); f += 20) REQUIRE(right.dot(j.at(f, joint::LHip) - j.at(f, joint::RHip)) < 0);
}

TEST_CASE("07_01.c3d: walking speed", "[c3d][data]") {
  GAITFLOW_REQUIRE_DATA();
  const double v = walking_speed(load_c3d(c3d_path("07_01")));
  REQUIRE(v > 1.0);  // measured 1.364 m/s (3.582 m in 2.625 s), as the BVH's 1.364
  REQUIRE(v < 2.0);
}

TEST_CASE("02_01.c3d loads: 343 frames", "[c3d][data]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_c3d(c3d_path("02_01"));
  REQUIRE(j.frames() == 343);  // header frames 50..392
  REQUIRE(j.fps == 120.0);
  REQUIRE(j.xyz.allFinite());
  const double v = walking_speed(j);
  REQUIRE(v > 0.8);  // measured 1.181 m/s
  REQUIRE(v < 2.0);
}

TEST_CASE("damaged copies of 07_01.c3d throw InputError naming the file", "[c3d][data][errors]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string bytes = read_bytes(c3d_path("07_01"));
  REQUIRE(bytes.size() == 214976);
  test::TempDir dir;
  const auto write = [&](const std::string& name, const std::string& b) {
    write_bytes(dir / name, b);
    return dir / name;
  };
  require_input_error(write("half.c3d", bytes.substr(0, bytes.size() / 2)), {"truncated"});
  require_input_error(write("last_byte.c3d", bytes.substr(0, bytes.size() - 1)), {"truncated"});
  std::string magic = bytes;
  magic[1] = static_cast<char>(magic[1] ^ 0xff);
  require_input_error(write("magic.c3d", magic), {"byte 1", "0x50"});
  require_input_error(write("short.c3d", bytes.substr(0, 300)), {"512"});
  require_input_error(write("empty.c3d", ""), {"empty"});
  // Parameter section past EOF: the header survives, the parameter blocks do not.
  require_input_error(write("params_cut.c3d", bytes.substr(0, 600)), {"parameter section"});
  // Absurd counts: last frame 65535 (+ header points) -> far more data than the file has.
  std::string frames = bytes;
  frames[8] = static_cast<char>(0xff);
  frames[9] = static_cast<char>(0xff);
  require_input_error(write("frames.c3d", frames), {"truncated"});
  std::string proc = bytes;
  proc[512 + 3] = 99;  // processor type byte of the parameter section
  require_input_error(write("proc.c3d", proc), {"processor type 99"});
  REQUIRE_THROWS_AS(load_c3d(dir / "does_not_exist.c3d"), InputError);
}

// ---- synthetic files -----------------------------------------------------------------------

TEST_CASE("the test's DEC float encoder matches the known VAX F encoding", "[c3d]") {
  // VAX F 1.0 = 0x4080 0x0000 (two little-endian words): bytes 80 40 00 00.
  REQUIRE(float_bytes(1.0f, Proc::Dec) == std::array<std::uint8_t, 4>{0x80, 0x40, 0x00, 0x00});
  REQUIRE(float_bytes(1.0f, Proc::Mips) == std::array<std::uint8_t, 4>{0x3f, 0x80, 0x00, 0x00});
  REQUIRE(float_bytes(-2.0f, Proc::Intel) == std::array<std::uint8_t, 4>{0x00, 0x00, 0x00, 0xc0});
}

TEST_CASE("synthetic C3D: markers to joints, Y-up metres, prefix stripped", "[c3d]") {
  test::TempDir dir;
  const Joints j = load_synth(dir, synth(), "float.c3d");
  REQUIRE(j.frames() == 3);
  REQUIRE(j.fps == 120.0);
  REQUIRE(j.xyz.allFinite());
  // Marker indices follow kMarkers: LFHD 0, RFHD 1, LSHO 2, ..., LANK 16, RANK 17.
  for (int f = 0; f < 3; ++f) {
    REQUIRE((j.at(f, joint::Head) - 0.5 * (synth_yup(0, f) + synth_yup(1, f))).norm() < 1e-6);
    REQUIRE((j.at(f, joint::LShoulder) - synth_yup(2, f)).norm() < 1e-6);
    REQUIRE((j.at(f, joint::RElbow) - synth_yup(5, f)).norm() < 1e-6);
    REQUIRE((j.at(f, joint::LWrist) - 0.5 * (synth_yup(6, f) + synth_yup(7, f))).norm() < 1e-6);
    REQUIRE((j.at(f, joint::RWrist) - 0.5 * (synth_yup(8, f) + synth_yup(9, f))).norm() < 1e-6);
    REQUIRE((j.at(f, joint::LHip) - 0.5 * (synth_yup(10, f) + synth_yup(11, f))).norm() < 1e-6);
    REQUIRE((j.at(f, joint::RHip) - 0.5 * (synth_yup(12, f) + synth_yup(13, f))).norm() < 1e-6);
    REQUIRE((j.at(f, joint::RKnee) - synth_yup(15, f)).norm() < 1e-6);
    REQUIRE((j.at(f, joint::RAnkle) - synth_yup(17, f)).norm() < 1e-6);
    REQUIRE((j.at(f, joint::Pelvis) - 0.5 * (j.at(f, joint::LHip) + j.at(f, joint::RHip))).norm() < 1e-12);
  }
  // Concretely: LKNE (k = 14) at frame 2 is lab (1420, 64, 1014) mm -> (1.420, 1.014, -0.064) m.
  REQUIRE((j.at(2, joint::LKnee) - Eigen::Vector3d(1.420, 1.014, -0.064)).norm() < 1e-6);
}

TEST_CASE("synthetic C3D: int16 data, DEC and MIPS encodings, analog samples, units, Y-up", "[c3d]") {
  test::TempDir dir;
  const Joints ref = load_synth(dir, synth(), "ref.c3d");
  SECTION("scaled int16 data") {
    Synth s = synth();
    s.scale = 0.5f;
    REQUIRE((load_synth(dir, s, "int.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
  }
  SECTION("DEC (VAX floats) and MIPS (big-endian)") {
    for (Proc p : {Proc::Dec, Proc::Mips}) {
      Synth s = synth();
      s.proc = p;
      REQUIRE((load_synth(dir, s, "proc.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
      s.scale = 0.5f;
      REQUIRE((load_synth(dir, s, "proc_int.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
    }
  }
  SECTION("analog samples between frames are skipped") {
    Synth s = synth();
    s.analog_per_frame = 7;
    REQUIRE((load_synth(dir, s, "analog.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
    s.scale = 0.5f;
    REQUIRE((load_synth(dir, s, "analog_int.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
    s.analog_in_header = false;  // 1 channel at 7 x the point rate: 7 samples per frame
    REQUIRE((load_synth(dir, s, "analog_param.c3d").xyz - ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
  }
  SECTION("POINT:UNITS cm") {
    Synth s = synth();
    s.units = "cm";
    REQUIRE((load_synth(dir, s, "cm.c3d").xyz - 10.0 * ref.xyz).cwiseAbs().maxCoeff() < 1e-9);
  }
  SECTION("POINT:Y_SCREEN +Y: the data are kept as they are") {
    Synth s = synth();
    s.y_screen = "+Y";
    const Joints j = load_synth(dir, s, "yup.c3d");
    const auto m = synth_marker(14, 1);
    REQUIRE((j.at(1, joint::LKnee) - Eigen::Vector3d(m[0], m[1], m[2]) / 1000.0).norm() < 1e-6);
  }
}

TEST_CASE("synthetic C3D: a negative residual makes the point NaN in that frame", "[c3d]") {
  test::TempDir dir;
  Synth s = synth();
  s.data[1][17][3] = -1.0f;  // RANK invalid in frame 1
  s.data[2][0][3] = -1.0f;   // LFHD invalid in frame 2
  for (float scale : {-0.1f, 0.5f}) {
    s.scale = scale;
    const Joints j = load_synth(dir, s, "invalid.c3d");
    REQUIRE(j.at(0, joint::RAnkle).allFinite());
    REQUIRE(j.at(1, joint::RAnkle).array().isNaN().all());
    REQUIRE(j.at(2, joint::RAnkle).allFinite());
    REQUIRE(j.at(2, joint::Head).array().isNaN().all());  // mean(LFHD, RFHD) with LFHD invalid
    REQUIRE(j.at(1, joint::Head).allFinite());
    REQUIRE(j.at(1, joint::LAnkle).allFinite());
  }
}

TEST_CASE("synthetic C3D: malformed files throw InputError", "[c3d][errors]") {
  test::TempDir dir;
  const auto write = [&](const std::string& name, const std::string& b) {
    write_bytes(dir / name, b);
    return dir / name;
  };
  {
    // LANK missing: a DataError (exit 3) listing the file's markers and what each set lacks.
    Synth s = synth();
    s.labels[16] = "sub:LANX";
    const std::string p = write("missing.c3d", encode(s));
    REQUIRE_THROWS_AS(load_c3d(p), DataError);
    for (const char* needle : {"POINT:LABELS", "LFHD RFHD LSHO", "LANX", "EXTRA", "the CMU set needs LANK (missing)",
                               "the Plug-in Gait set needs LANK, LASI, RASI, LPSI+RPSI or SACR (missing)",
                               "--markers"})
      REQUIRE_THROWS_WITH(load_c3d(p), Contains(p) && Contains(needle));
    try {
      load_c3d(p);
    } catch (const DataError& e) {
      REQUIRE(e.exit_code() == 3);
    }
  }
  {
    Synth s = synth();
    s.units = "ft";
    require_input_error(write("units.c3d", encode(s)), {"POINT:UNITS"});
    s.units = "\x1b]0;PWNED\x07";  // echoed escaped, never raw to the terminal
    require_input_error(write("units_escape.c3d", encode(s)), {"POINT:UNITS '\\x1b]0;PWNED\\x07'"});
    REQUIRE_THROWS_WITH(load_c3d(dir / "units_escape.c3d"), !Contains("\x1b") && !Contains("\x07"));
  }
  for (float rate : {1e12f, 1e30f, 20000.0f, 0.5f, 1e-30f}) {
    // Rates outside 1..10000 Hz: 1e12 crashed the cycle detector (an int overflow).
    Synth s = synth();
    s.rate = rate;
    require_input_error(write("rate.c3d", encode(s)), {"POINT:RATE", "1..10000 Hz"});
  }
  for (float rate : {1.0f, 10000.0f}) {
    Synth s = synth();
    s.rate = rate;
    REQUIRE(load_synth(dir, s, "rate_ok.c3d").fps == rate);
  }
  {
    std::string b = encode(synth());
    b[2] = 20;  // header point count 20, POINT:USED 19
    require_input_error(write("used.c3d", b), {"POINT:USED"});
  }
  {
    std::string b = encode(synth());
    b[512 + 2] = 100;  // 100 parameter blocks: past the end of the file
    require_input_error(write("blocks.c3d", b), {"parameter section", "past the end"});
  }
  {
    std::string b = encode(synth());
    b[0] = static_cast<char>(250);  // parameter block far past the end
    require_input_error(write("pblock.c3d", b), {"parameter section"});
  }
  {
    std::string b = encode(synth());
    b.resize(b.size() - 512);  // drop the padded data block: truncated point data
    require_input_error(write("cut.c3d", b), {"truncated"});
  }
  {
    // A parameter whose dimensions claim more data than the parameter section holds.
    std::string b = encode(synth());
    const std::size_t at = b.find("LABELS", 512);
    REQUIRE(at != std::string::npos);
    b[at + 6 + 2 + 2] = static_cast<char>(255);  // dims[0] = 255 (was 16)
    b[at + 6 + 2 + 3] = static_cast<char>(255);  // dims[1] = 255 (was 19)
    require_input_error(write("dims.c3d", b), {"LABELS", "past the parameter section"});
  }
}

// ---- marker sets, units, events, feet (issue 21) -------------------------------------------

namespace {

/// `bytes` with every label "...:FROM" of POINT:LABELS renamed "...:TO" (same length).
std::string relabel(std::string bytes, const std::vector<std::pair<std::string, std::string>>& renames) {
  const std::size_t data_at = static_cast<std::size_t>(static_cast<std::uint8_t>(bytes[16]) |
                                                       static_cast<std::uint8_t>(bytes[17]) << 8) * 512 - 512;
  for (const auto& [from, to] : renames) {
    REQUIRE(from.size() == to.size());
    const std::string needle = ":" + from + " ";
    std::size_t at = bytes.find(needle, 512);
    REQUIRE(at != std::string::npos);
    REQUIRE(at < data_at);  // in the parameter section
    bytes.replace(at + 1, from.size(), to);
    REQUIRE(bytes.find(needle, 512) > data_at);  // one label each
  }
  return bytes;
}

const std::vector<std::pair<std::string, std::string>> kCmuToPig{
    {"LFWT", "LASI"}, {"RFWT", "RASI"}, {"LBWT", "LPSI"}, {"RBWT", "RPSI"}};

/// The test's own Harrington et al. (2007) hip centres, written from the paper's equations.
std::array<Eigen::Vector3d, 2> harrington(const Eigen::Vector3d& lasi, const Eigen::Vector3d& rasi,
                                          const Eigen::Vector3d& lpsi, const Eigen::Vector3d& rpsi) {
  const Eigen::Vector3d o = (lasi + rasi) / 2, psis = (lpsi + rpsi) / 2;
  const Eigen::Vector3d z = (rasi - lasi) / (rasi - lasi).norm();
  const Eigen::Vector3d y = z.cross(o - psis).normalized();  // superior: normal of the ASIS-PSIS plane
  const Eigen::Vector3d x = y.cross(z);                      // anterior
  const double pw = (rasi - lasi).norm() * 1000, pd = x.dot(o - psis) * 1000;  // mm
  const Eigen::Vector3d l(-0.24 * pd - 9.9, -0.30 * pw - 10.9, -(0.33 * pw + 7.3));
  const Eigen::Vector3d r(l.x(), l.y(), -l.z());
  const auto world = [&](const Eigen::Vector3d& v) -> Eigen::Vector3d {
    return o + (v.x() * x + v.y() * y + v.z() * z) / 1000;
  };
  return {world(l), world(r)};
}

std::string write_map(const test::TempDir& dir, const std::string& name, const std::string& json) {
  const std::string p = dir / name;
  std::ofstream(p) << json;
  return p;
}

const char* const kCmuMap = R"({
  "name": "CMU by hand",
  "joints": {
    "head": ["LFHD", "RFHD"], "left_shoulder": "LSHO", "right_shoulder": "RSHO",
    "left_elbow": "LELB", "right_elbow": "RELB", "left_wrist": ["LWRA", "LWRB"], "right_wrist": ["RWRA", "RWRB"],
    "left_hip": ["LFWT", "LBWT"], "right_hip": ["RFWT", "RBWT"], "left_knee": "LKNE", "right_knee": "RKNE",
    "left_ankle": "LANK", "right_ankle": "RANK"
  },
  "feet": {"left_heel": "LHEE", "left_toe": "LTOE", "right_heel": "RHEE", "right_toe": "RTOE"}
})";

}  // namespace

TEST_CASE("07_01.c3d relabelled Plug-in Gait: the same joints, hips by the Harrington regression",
          "[c3d][data][markers]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string bytes = read_bytes(c3d_path("07_01"));
  const Joints cmu = load_c3d_bytes_as(bytes, "cmu.c3d", &cmu_marker_set());  // = auto-detection
  const Joints pig = load_c3d_bytes(relabel(bytes, kCmuToPig), "pig.c3d");
  REQUIRE(pig.frames() == cmu.frames());
  // Every joint but the hips and the joint made from them (pelvis): bit for bit.
  for (int k = 0; k < kJoints; ++k) {
    if (k == joint::LHip || k == joint::RHip || k == joint::Pelvis) continue;
    INFO("joint " << kJointNames[k]);
    REQUIRE(pig.xyz.middleCols(3 * k, 3) == cmu.xyz.middleCols(3 * k, 3));
  }
  REQUIRE(pig.feet == cmu.feet);
  REQUIRE(cmu.feet.rows() == cmu.frames());  // the CMU set has LHEE/LTOE/RHEE/RTOE
  // The hips: the test's own reading of Harrington et al. (2007) from the four pelvis markers
  // (loaded as "joints" through a map that puts each marker on a joint of its own).
  test::TempDir dir;
  const std::string map = write_map(dir, "pelvis.json", R"({"joints": {
      "head": "LFHD", "left_shoulder": "LSHO", "right_shoulder": "RSHO", "left_elbow": "LELB", "right_elbow": "RELB",
      "left_wrist": "LFWT", "right_wrist": "RFWT", "left_hip": "LBWT", "right_hip": "RBWT",
      "left_knee": "LKNE", "right_knee": "RKNE", "left_ankle": "LANK", "right_ankle": "RANK"}})");
  write_bytes(dir / "cmu.c3d", bytes);
  const Joints markers = load_c3d(dir / "cmu.c3d", map);
  double max_formula = 0, mean_dist = 0, max_dist = 0, mean_down = 0;
  for (int f = 0; f < cmu.frames(); ++f) {
    const auto h = harrington(markers.at(f, joint::LWrist), markers.at(f, joint::RWrist), markers.at(f, joint::LHip),
                              markers.at(f, joint::RHip));
    max_formula = std::max({max_formula, (pig.at(f, joint::LHip) - h[0]).norm(), (pig.at(f, joint::RHip) - h[1]).norm()});
    for (int side : {joint::LHip, joint::RHip}) {
      const Eigen::Vector3d d = pig.at(f, side) - cmu.at(f, side);
      mean_dist += d.norm() / (2 * cmu.frames());
      max_dist = std::max(max_dist, d.norm());
      mean_down += -d.y() / (2 * cmu.frames());
    }
  }
  REQUIRE(max_formula < 1e-12);  // the same equations, computed two ways
  // Against the CMU hips (the mean of the front and back waist markers of a side): the predicted
  // centre lies 0.30 PW + 10.9 mm below the ASIS plane (PW ~ 0.25 m: ~86 mm), medial by
  // PW/2 - (0.33 PW + 7.3 mm) (~35 mm) and near the waist markers' mean front-to-back (-0.24 PD -
  // 9.9 mm from mid-ASIS against PD/2), so 60..130 mm apart and mostly downwards. Measured:
  // mean 102 mm (max 109 mm), 96 mm of it down.
  INFO("mean " << mean_dist << " max " << max_dist << " down " << mean_down);
  REQUIRE(mean_dist > 0.06);
  REQUIRE(max_dist < 0.13);
  REQUIRE(mean_down > 0.06);
  REQUIRE(mean_down < 0.11);
  // The pelvis is still the mean of the hips.
  for (int f = 0; f < pig.frames(); f += 37)
    REQUIRE((pig.at(f, joint::Pelvis) - 0.5 * (pig.at(f, joint::LHip) + pig.at(f, joint::RHip))).norm() < 1e-15);
  // A Plug-in Gait file with SACR instead of LPSI/RPSI: hips from SACR.
  const Joints sacr = load_c3d_bytes(relabel(bytes, {{"LFWT", "LASI"}, {"RFWT", "RASI"}, {"LBWT", "SACR"}}), "s.c3d");
  REQUIRE(sacr.xyz.allFinite());
  REQUIRE((sacr.at(0, joint::LHip) - pig.at(0, joint::LHip)).norm() > 1e-4);  // another posterior point
  REQUIRE((sacr.at(0, joint::LHip) - pig.at(0, joint::LHip)).norm() < 0.05);
}

TEST_CASE("07_01.c3d with a user marker map: exactly the same joints and feet", "[c3d][data][markers]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string bytes = read_bytes(c3d_path("07_01"));
  write_bytes(dir / "cmu.c3d", bytes);
  const Joints cmu = load_c3d(dir / "cmu.c3d");
  REQUIRE(load_c3d(dir / "cmu.c3d", "cmu").xyz == cmu.xyz);  // the built-in CMU set by name
  REQUIRE(load_c3d(dir / "cmu.c3d", "cmu-anatomical").xyz == load_c3d(dir / "cmu.c3d", "anatomical").xyz);
  const Joints by_map = load_c3d(dir / "cmu.c3d", write_map(dir, "cmu.json", kCmuMap));
  REQUIRE(by_map.xyz == cmu.xyz);
  REQUIRE(by_map.feet == cmu.feet);
  // The reference: the joints as load_c3d made them before the marker sets, 0.5 * (a + b) of the
  // two markers of the head, wrists and hips (the other joints are one marker each), bit for bit.
  const Joints raw = load_c3d(dir / "cmu.c3d", write_map(dir, "raw.json", R"({"joints": {
      "head": "LFHD", "left_shoulder": "RFHD", "right_shoulder": "LWRA", "left_elbow": "LWRB", "right_elbow": "RWRA",
      "left_wrist": "RWRB", "right_wrist": "LFWT", "left_hip": "LBWT", "right_hip": "RFWT", "left_knee": "RBWT",
      "right_knee": "LSHO", "left_ankle": "RSHO", "right_ankle": "LKNE"}})"));
  const auto m = [&](int f, int slot) -> Eigen::Vector3d { return raw.at(f, slot); };
  for (int f = 0; f < cmu.frames(); ++f) {
    REQUIRE(cmu.at(f, joint::Head) == 0.5 * (m(f, joint::Head) + m(f, joint::LShoulder)));
    REQUIRE(cmu.at(f, joint::LWrist) == 0.5 * (m(f, joint::RShoulder) + m(f, joint::LElbow)));
    REQUIRE(cmu.at(f, joint::RWrist) == 0.5 * (m(f, joint::RElbow) + m(f, joint::LWrist)));
    REQUIRE(cmu.at(f, joint::LHip) == 0.5 * (m(f, joint::RWrist) + m(f, joint::LHip)));
    REQUIRE(cmu.at(f, joint::RHip) == 0.5 * (m(f, joint::RHip) + m(f, joint::LKnee)));
    REQUIRE(cmu.at(f, joint::LShoulder) == m(f, joint::RKnee));
    REQUIRE(cmu.at(f, joint::RShoulder) == m(f, joint::LAnkle));
    REQUIRE(cmu.at(f, joint::LKnee) == m(f, joint::RAnkle));
  }
  // A lab's own names: the CMU hips as the mean of that lab's LASI+LPSI (no regression).
  write_bytes(dir / "pig.c3d", relabel(bytes, kCmuToPig));
  std::string lab = kCmuMap;
  lab.replace(lab.find(R"(["LFWT", "LBWT"])"), 16, R"(["LASI", "LPSI"])");
  lab.replace(lab.find(R"(["RFWT", "RBWT"])"), 16, R"(["RASI", "RPSI"])");
  REQUIRE(load_c3d(dir / "pig.c3d", write_map(dir, "lab.json", lab)).xyz == cmu.xyz);
  // The same map on the file of CMU names: the error lists what the map expected.
  REQUIRE_THROWS_AS(load_c3d(dir / "cmu.c3d", dir / "lab.json"), DataError);
  REQUIRE_THROWS_WITH(load_c3d(dir / "cmu.c3d", dir / "lab.json"),
                      Contains("the CMU by hand set needs LASI, LPSI, RASI, RPSI (missing)") &&
                          !Contains("--markers"));
}

TEST_CASE("marker maps: malformed maps are InputErrors naming the file and the member", "[c3d][markers][errors]") {
  const auto err = [](const std::string& json, const std::string& needle) {
    INFO(json);
    REQUIRE_THROWS_AS(parse_marker_map(json, "m.json"), InputError);
    REQUIRE_THROWS_WITH(parse_marker_map(json, "m.json"), Contains("m.json") && Contains(needle));
  };
  err("{", "line 1, column 2");
  err("[]", "a marker map is a JSON object");
  err(R"({"joints": {"left_foot": "LTOE"}})", "unknown joint 'left_foot'");
  err(R"({"joints": {"pelvis": "SACR"}})", "unknown joint 'pelvis'");
  err(R"({"joints": {"head": []}})", "joints.head: no markers");
  err(R"({"joints": {"head": 3}})", "joints.head: give a marker name");
  err(R"({"joints": {"head": "LFHD"}})", "joints.left_hip: missing");
  err(R"({"jionts": {}})", "unknown member 'jionts'");
  err(R"({"hip_regression": {"left_asis": "LASI"}})", "needs left_asis, right_asis and posterior");
  err(R"({"hip_regression": {"method": "davis"}})", "only \"harrington2007\"");
  err(R"({"feet": {"left_heel": "LHEE"}})", "name all four");
  // A valid map with the regression, prefixes and case ignored.
  const MarkerSet m = parse_marker_map(R"({"name": "lab", "joints": {"head": "s:lfhd", "left_shoulder": "LSHO",
      "right_shoulder": "RSHO", "left_elbow": "LELB", "right_elbow": "RELB", "left_wrist": "LWRA",
      "right_wrist": "RWRA", "left_knee": "LKNE", "right_knee": "RKNE", "left_ankle": "LANK", "right_ankle": "RANK"},
      "hip_regression": {"method": "harrington2007", "left_asis": "L_ASIS", "right_asis": "R_ASIS",
                         "posterior": ["SACRUM"]}})", "m.json");
  REQUIRE(m.name == "lab");
  REQUIRE(m.hip_regression);
  REQUIRE(m.joints[joint::Head] == std::vector<std::string>{"LFHD"});
  REQUIRE(m.posterior == std::vector<std::vector<std::string>>{{"SACRUM"}});
  REQUIRE(m.left_asis == "L_ASIS");
}

TEST_CASE("synthetic C3D: POINT:UNITS m and mm give the same joints", "[c3d][markers]") {
  test::TempDir dir;
  Synth mm = synth(), m = synth();
  m.units = "m";
  for (auto& fr : m.data)
    for (auto& p : fr)
      for (int c = 0; c < 3; ++c) p[static_cast<std::size_t>(c)] /= 1000.0f;
  const Joints a = load_synth(dir, mm, "mm.c3d"), b = load_synth(dir, m, "m.c3d");
  // float data: the metres are the millimetres / 1000 rounded to float (relative 6e-8)
  REQUIRE((a.xyz - b.xyz).cwiseAbs().maxCoeff() < 1e-6);
  REQUIRE((a.at(2, joint::LKnee) - Eigen::Vector3d(1.420, 1.014, -0.064)).norm() < 1e-6);
  REQUIRE(a.feet.size() == 0);  // no heel/toe markers: no feet
}

TEST_CASE("synthetic C3D: EVENT group read back, relative to the first frame", "[c3d][markers]") {
  test::TempDir dir;
  Synth s = synth(20);
  s.first_frame = 13;  // frame 13 of the capture is Joints frame 0, 0.1 s after frame 1 at 120 Hz
  s.events = {{"Right", "Foot Off", 0, 0.5f},    {"Left", "Foot Strike", 0, 0.25f},
              {"General", "Foot Strike", 0, 0.3f},  // not a foot: skipped
              {"Left", "Event", 0, 0.3f},           // not a gait event: skipped
              {"right", "Foot Strike", 1, 2.0f}};   // 1 min 2 s
  const Joints j = load_synth(dir, s, "events.c3d");
  REQUIRE(j.file_events.size() == 3);
  const auto& e = j.file_events;
  REQUIRE(e[0].side == "left");
  REQUIRE(e[0].kind == "heel_strike");
  REQUIRE(e[0].time_s == Approx(0.25 - 0.1).margin(1e-12));
  REQUIRE(e[1].side == "right");
  REQUIRE(e[1].kind == "toe_off");
  REQUIRE(e[1].time_s == Approx(0.4).margin(1e-12));
  REQUIRE(e[2].kind == "heel_strike");
  REQUIRE(e[2].time_s == Approx(61.9).margin(1e-9));
  REQUIRE(load_synth(dir, synth(), "none.c3d").file_events.empty());
  const C3dInfo info = read_c3d_info(dir / "events.c3d");
  REQUIRE(info.events.size() == 3);
  REQUIRE(info.marker_set == "CMU");
  REQUIRE(info.first_frame == 13);
  REQUIRE(info.frames == 20);
}

TEST_CASE("synthetic C3D: heel and toe markers fill Joints::feet, info reports analog channels", "[c3d][markers]") {
  test::TempDir dir;
  Synth s = synth();
  for (const char* m : {"LHEE", "LTOE", "RHEE", "RTOE"}) {
    s.labels.push_back(std::string("sub:") + m);
    for (int f = 0; f < 3; ++f) s.data[static_cast<std::size_t>(f)].push_back(synth_marker(static_cast<int>(s.labels.size()) - 1, f));
  }
  s.analog_per_frame = 4;
  const Joints j = load_synth(dir, s, "feet.c3d");
  REQUIRE(j.feet.rows() == 3);
  REQUIRE(j.feet.cols() == 12);
  for (int f = 0; f < 3; ++f)
    for (int k = 0; k < 4; ++k)
      REQUIRE((j.feet.row(f).segment<3>(3 * k).transpose() - synth_yup(19 + k, f)).norm() < 1e-6);
  const C3dInfo info = read_c3d_info(dir / "feet.c3d");
  REQUIRE(info.analog_channels == 1);
  REQUIRE(info.analog_rate == 480.0);
  REQUIRE(info.analog_per_frame == 4);
  REQUIRE(info.units == "mm");
  REQUIRE(info.labels.size() == 23);
  // A map that requires feet on a file without them.
  Synth nofeet = synth();
  write_bytes(dir / "nofeet.c3d", encode(nofeet));
  REQUIRE_THROWS_WITH(load_c3d(dir / "nofeet.c3d", write_map(dir, "cmu.json", kCmuMap)),
                      Contains("LHEE, LTOE, RHEE, RTOE (missing)"));
}

TEST_CASE("ingest and info of lab C3D files: Plug-in Gait detected, --markers, exit codes", "[c3d][data][markers]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  std::filesystem::create_directories(dir / "data/c3d/07");
  write_bytes(dir / "data/c3d/07/07_01.c3d", relabel(read_bytes(c3d_path("07_01")), kCmuToPig));
  const std::string base = "ingest --data '" + (dir / "data") + "' --trials 07_01 --format c3d --store ";
  REQUIRE(test::run_cli(base + (dir / "pig.h5"), dir / "pig.log") == 0);
  REQUIRE(test::run_cli("info " + (dir / "data/c3d/07/07_01.c3d"), dir / "info.log") == 0);
  const std::string info = test::slurp(dir / "info.log");
  INFO(info);
  for (const char* needle : {"41 points, 316 frames (from frame 235) at 120 Hz", "analog: 0 channels at 600 Hz",
                             "marker set: Plug-in Gait", "liu:LASI", "events: 0"})
    REQUIRE(info.find(needle) != std::string::npos);
  // A map the file does not fit: exit 3, naming the missing markers; a malformed map: exit 2.
  const std::string cmu_map = write_map(dir, "cmu.json", kCmuMap);
  REQUIRE(test::run_cli(base + (dir / "x.h5") + " --markers " + cmu_map, dir / "x.log") == 3);
  REQUIRE(test::slurp(dir / "x.log").find("the CMU by hand set needs LFWT, LBWT, RFWT, RBWT (missing)") != std::string::npos);
  REQUIRE(test::run_cli(base + (dir / "y.h5") + " --markers " + write_map(dir, "bad.json", "{\"joints\": 3}")) == 2);
  REQUIRE(test::run_cli(base + (dir / "z.h5") + " --markers " + (dir / "none.json")) == 2);  // no such file
  // The store's hips are the regression's: the same as load_c3d of the file.
  const Joints j = load_c3d(dir / "data/c3d/07/07_01.c3d");
  const auto stored = Store::open_read(dir / "pig.h5").read_f64("/trials/07_01/joints").data;
  REQUIRE(stored == std::vector<double>(j.xyz.data(), j.xyz.data() + j.xyz.size()));
}

// ---- anatomical joint centres (issue 17): each rule on hand-made markers ---------------------

namespace {

/// A proper rotation (yaw 30, pitch -10, roll 5 degrees) and an offset: every rule must be
/// invariant under it (a lab frame is any proper frame).
Eigen::Vector3d pose(const Eigen::Vector3d& body) {
  const Eigen::Matrix3d r = (Eigen::AngleAxisd(0.5236, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(-0.1745, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(0.0873, Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  return r * body + Eigen::Vector3d(2.0, 0.1, -1.5);
}
Eigen::Vector3d posed_axis(const Eigen::Vector3d& body_axis) { return pose(body_axis) - pose(Eigen::Vector3d::Zero()); }

}  // namespace

TEST_CASE("joint centres: ISB thorax frame from C7, CLAV, STRN, T10", "[c3d][joint_centres]") {
  // Body frame: x anterior, y up, z right. IJ 1.40 m up and 6 cm in front of C7 (1.45 m up);
  // PX 1.20 m up and in front, T10 1.20 m up behind: the long axis is vertical.
  const Eigen::Vector3d clav(0.06, 1.40, 0), c7(-0.06, 1.45, 0), strn(0.08, 1.20, 0), t10(-0.10, 1.20, 0);
  const SegmentFrame f = thorax_frame(pose(c7), pose(clav), pose(strn), pose(t10));
  // y: from mid(STRN, T10) = (-0.01, 1.20) to mid(CLAV, C7) = (0, 1.425): tilted forward by atan(0.01/0.225).
  const Eigen::Vector3d y = Eigen::Vector3d(0.01, 0.225, 0).normalized();
  CHECK((f.y - posed_axis(y)).norm() < 1e-12);
  CHECK((f.z - posed_axis(Eigen::Vector3d::UnitZ())).norm() < 1e-12);  // the plane is the sagittal one
  CHECK((f.x - posed_axis(y.cross(Eigen::Vector3d::UnitZ()))).norm() < 1e-12);
  CHECK((f.origin - pose(clav)).norm() < 1e-12);
  CHECK(f.x.cross(f.y).dot(f.z) == Approx(1.0));  // right-handed, orthonormal
}

TEST_CASE("joint centres: shoulders 17% of the biacromial width below the acromions (Rab 2002)",
          "[c3d][joint_centres]") {
  SegmentFrame thorax;
  thorax.origin = pose(Eigen::Vector3d(0, 1.4, 0));
  thorax.x = posed_axis(Eigen::Vector3d::UnitX());
  thorax.y = posed_axis(Eigen::Vector3d::UnitY());
  thorax.z = posed_axis(Eigen::Vector3d::UnitZ());
  const Eigen::Vector3d lsho(0, 1.45, -0.20), rsho(0, 1.45, 0.20);  // 0.40 m apart
  const auto s = shoulder_joint_centres(pose(lsho), pose(rsho), thorax);
  CHECK((s[0] - pose(Eigen::Vector3d(0, 1.45 - 0.068, -0.20))).norm() < 1e-12);
  CHECK((s[1] - pose(Eigen::Vector3d(0, 1.45 - 0.068, 0.20))).norm() < 1e-12);
  const auto half = shoulder_joint_centres(pose(lsho), pose(rsho), thorax, 0.5);
  CHECK((half[1] - pose(Eigen::Vector3d(0, 1.25, 0.20))).norm() < 1e-12);
}

TEST_CASE("joint centres: knee, ankle, elbow medial of the lateral marker, orthogonal to the segment",
          "[c3d][joint_centres]") {
  // A left thigh leaning 0.1 m outwards over 0.4 m; the pelvis's right axis (+z) is medial.
  const Eigen::Vector3d hip(0, 0.9, -0.10), kne(0, 0.5, -0.20);
  const Eigen::Vector3d c = medial_joint_centre(pose(kne), pose(hip), posed_axis(Eigen::Vector3d::UnitZ()), 0.057);
  CHECK((c - pose(kne)).norm() == Approx(0.057));
  CHECK((c - pose(kne)).dot(pose(kne) - pose(hip)) == Approx(0.0).margin(1e-12));  // orthogonal to the thigh
  // Along z made orthogonal to the thigh direction (0, -0.4, -0.1)/|.|: (0, -0.1, 0.4)/|.|.
  const Eigen::Vector3d expect = kne + 0.057 * Eigen::Vector3d(0, -0.1, 0.4).normalized();
  CHECK((c - pose(expect)).norm() < 1e-12);
  // The right side: medial is -z; a vertical shank moves straight inwards.
  const Eigen::Vector3d rk(0, 0.5, 0.15), ra(0, 0.1, 0.15);
  CHECK((medial_joint_centre(pose(ra), pose(rk), -posed_axis(Eigen::Vector3d::UnitZ()), 0.042) -
         pose(Eigen::Vector3d(0, 0.1, 0.108)))
            .norm() < 1e-12);
  // NaN in, NaN out.
  const Eigen::Vector3d nan = Eigen::Vector3d::Constant(std::nan(""));
  CHECK(!medial_joint_centre(nan, hip, Eigen::Vector3d::UnitZ(), 0.05).allFinite());
}

TEST_CASE("joint centres: the pelvis frame is Harrington's, CMU anatomical set on a synthetic file",
          "[c3d][joint_centres]") {
  const Eigen::Vector3d lasi(0.05, 1.0, -0.12), rasi(0.05, 1.0, 0.12), mpsi(-0.12, 1.03, 0);
  const SegmentFrame p = pelvis_frame(pose(lasi), pose(rasi), pose(mpsi));
  CHECK((p.z - posed_axis(Eigen::Vector3d::UnitZ())).norm() < 1e-12);
  CHECK((p.x - posed_axis(Eigen::Vector3d(0.17, -0.03, 0).normalized())).norm() < 1e-12);
  const auto h = hip_joint_centres(pose(lasi), pose(rasi), pose(mpsi));
  const double pw = 0.24, pd = (Eigen::Vector3d(0.17, -0.03, 0)).norm();
  const Eigen::Vector3d local(-0.24 * pd - 0.0099, -0.30 * pw - 0.0109, 0.33 * pw + 0.0073);
  CHECK((h[1] - (p.origin + local.x() * p.x + local.y() * p.y + local.z() * p.z)).norm() < 1e-12);
  // The built-in set: its markers, looked up by name; detection prefers it when the file has them.
  const MarkerSet& a = cmu_anatomical_marker_set();
  CHECK(a.anatomical);
  CHECK(a.hip_regression);
  CHECK(a.left_asis == "LFWT");
  CHECK(builtin_marker_set("CMU-Anatomical") == &a);
  CHECK(builtin_marker_set("cmu") == &cmu_marker_set());
  CHECK(builtin_marker_set("cmu.json") == nullptr);
  std::vector<std::string> labels;
  for (const char* m : {"LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "LSHO", "LELB", "LWRA", "LWRB",
                        "RSHO", "RELB", "RWRA", "RWRB", "LFWT", "RFWT", "LBWT", "RBWT", "LKNE", "LANK", "RKNE", "RANK"})
    labels.push_back(std::string("s:") + m);
  CHECK(resolve_markers(labels, nullptr, "x.c3d").set == &cmu_marker_set());  // SPEC §1's set by default
  CHECK(is_anatomical_detection("Anatomical"));
  CHECK(resolve_markers_among(labels, anatomical_detection(), "x.c3d").set == &a);
  labels.erase(labels.begin() + 4);  // no C7: the CMU set
  CHECK(resolve_markers_among(labels, anatomical_detection(), "x.c3d").set == &cmu_marker_set());
  REQUIRE_THROWS_WITH(resolve_markers(labels, &a, "x.c3d"), Contains("the CMU anatomical set needs C7 (missing)"));
}
