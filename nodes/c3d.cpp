// C3D reader; see c3d.hpp for the format subset and the conventions.
#include "nodes/c3d.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string_view>
#include <vector>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "nodes/body_model.hpp"
#include "nodes/c3d_joint_centres.hpp"
#include "nodes/c3d_markers.hpp"
#include "nodes/detail/text_lines.hpp"

namespace gaitflow {
namespace {

constexpr std::size_t kBlock = 512;  ///< C3D block size (header, parameters, data start)

enum class Processor : std::uint8_t { Intel = 84, Dec = 85, Mips = 86 };

/// One parameter record: where its data lie in the file (nothing is copied).
struct Param {
  std::string group, name;  ///< upper case
  int type = 0;             ///< -1 char, 1 byte, 2 int16, 4 float
  std::vector<std::size_t> dims;
  std::size_t offset = 0;  ///< file offset of the data
  std::size_t count = 0;   ///< number of elements (product of dims; 1 for a scalar)
};

std::string upper(std::string_view s) {
  std::string u(s);
  for (char& c : u) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return u;
}

std::string_view trim(std::string_view s) {
  const auto keep = [](char c) { return c != ' ' && c != '\0' && c != '\t' && c != '\r' && c != '\n'; };
  while (!s.empty() && !keep(s.front())) s.remove_prefix(1);
  while (!s.empty() && !keep(s.back())) s.remove_suffix(1);
  return s;
}

class C3dReader {
 public:
  C3dReader(const std::string& path, std::string_view bytes) : path_(path), bytes_(bytes) {}

  /// `among` empty: `set`, or (nullptr) auto-detection; else the first of `among` that fits.
  Joints read(const MarkerSet* set, const std::vector<const MarkerSet*>& among = {}) {
    read_header_and_preamble();
    read_parameters();
    const Layout l = layout();
    Joints j = read_points(l, among.empty() ? resolve_markers(labels(l.points), set, path_)
                                            : resolve_markers_among(labels(l.points), among, path_));
    j.file_events = events(l);
    return j;
  }

  C3dInfo info(const MarkerSet* set, const std::vector<const MarkerSet*>& among = {}) {
    read_header_and_preamble();
    read_parameters();
    const Layout l = layout();
    C3dInfo i;
    i.points = l.points;
    i.frames = l.frames;
    i.first_frame = hdr_first_;
    i.rate = l.rate;
    i.units = units_name();
    i.labels = labels(l.points);
    i.analog_channels = count("ANALOG", "USED").value_or(0);
    i.analog_rate = number("ANALOG", "RATE").value_or(0);
    i.analog_per_frame = l.analog;
    i.events = events(l);
    try {
      i.marker_set = (among.empty() ? resolve_markers(i.labels, set, path_)
                                    : resolve_markers_among(i.labels, among, path_)).set->name;
    } catch (const DataError& e) {
      i.marker_set_error = e.what();
    }
    return i;
  }

 private:
  [[noreturn]] void fail(std::size_t offset, const std::string& what) const {
    throw InputError(path_, "byte " + std::to_string(offset), what);
  }

  // ---- bounds-checked primitive reads in the file's processor format ---------------------

  void need(std::size_t offset, std::size_t n, std::string_view what) const {
    if (offset > bytes_.size() || n > bytes_.size() - offset)
      fail(offset, std::string(what) + " runs past the end of the file (" + std::to_string(bytes_.size()) + " bytes)");
  }
  std::uint8_t u8(std::size_t off) const {
    need(off, 1, "a byte");
    return static_cast<std::uint8_t>(bytes_[off]);
  }
  std::int8_t i8(std::size_t off) const { return static_cast<std::int8_t>(u8(off)); }
  std::uint16_t u16(std::size_t off) const {
    need(off, 2, "a 16-bit word");
    const auto b0 = static_cast<std::uint16_t>(static_cast<std::uint8_t>(bytes_[off]));
    const auto b1 = static_cast<std::uint16_t>(static_cast<std::uint8_t>(bytes_[off + 1]));
    return proc_ == Processor::Mips ? static_cast<std::uint16_t>((b0 << 8) | b1)
                                    : static_cast<std::uint16_t>((b1 << 8) | b0);
  }
  std::int16_t i16(std::size_t off) const { return static_cast<std::int16_t>(u16(off)); }
  /// 32-bit float: IEEE little-endian (Intel), IEEE big-endian (MIPS) or VAX F (DEC).
  double f32(std::size_t off) const {
    need(off, 4, "a 32-bit float");
    std::array<std::uint32_t, 4> b{};
    for (std::size_t k = 0; k < 4; ++k) b[k] = static_cast<std::uint8_t>(bytes_[off + k]);
    switch (proc_) {
      case Processor::Intel: return std::bit_cast<float>(b[0] | b[1] << 8 | b[2] << 16 | b[3] << 24);
      case Processor::Mips: return std::bit_cast<float>(b[3] | b[2] << 8 | b[1] << 16 | b[0] << 24);
      case Processor::Dec: {
        // VAX F: two little-endian 16-bit words, the first holding sign, 8-bit exponent
        // (bias 128) and the top 7 fraction bits; value = 0.1fff... * 2^(e - 128).
        const std::uint32_t w = (b[1] << 24) | (b[0] << 16) | (b[3] << 8) | b[2];
        const auto e = static_cast<int>((w >> 23) & 0xffu);
        const bool negative = (w >> 31) != 0;
        if (e == 0) return negative ? std::numeric_limits<double>::quiet_NaN() : 0.0;  // reserved operand / 0
        const double mant = 1.0 + static_cast<double>(w & 0x7fffffu) / 8388608.0;
        const double v = std::ldexp(mant, e - 129);
        return negative ? -v : v;
      }
    }
    return 0;  // unreachable
  }

  // ---- header ----------------------------------------------------------------------------

  void read_header_and_preamble() {
    if (bytes_.empty()) fail(0, "empty file");
    if (bytes_.size() < kBlock)
      fail(bytes_.size(),
           "file ends after " + std::to_string(bytes_.size()) + " bytes, inside the 512-byte C3D header");
    if (u8(1) != 0x50) fail(1, "not a C3D file: header byte 1 is " + std::to_string(u8(1)) + ", expected 80 (0x50)");
    const std::size_t pblock = u8(0);
    if (pblock < 2) fail(0, "parameter section block " + std::to_string(pblock) + " is invalid");
    param_start_ = (pblock - 1) * kBlock;
    need(param_start_, 4, "the parameter section (block " + std::to_string(pblock) + ")");
    const std::size_t nblocks = u8(param_start_ + 2);
    const std::uint8_t proc = u8(param_start_ + 3);
    if (proc == 84) proc_ = Processor::Intel;
    else if (proc == 85) proc_ = Processor::Dec;
    else if (proc == 86) proc_ = Processor::Mips;
    else fail(param_start_ + 3, "unknown processor type " + std::to_string(proc) + " (84 Intel, 85 DEC, 86 MIPS)");
    if (nblocks == 0) fail(param_start_ + 2, "the parameter section declares 0 blocks");
    param_end_ = param_start_ + nblocks * kBlock;
    if (param_end_ > bytes_.size())
      fail(param_start_ + 2, "the parameter section (" + std::to_string(nblocks) + " blocks, bytes " +
                                 std::to_string(param_start_) + ".." + std::to_string(param_end_) +
                                 ") runs past the end of the file (" + std::to_string(bytes_.size()) + " bytes)");

    hdr_points_ = u16(2);
    hdr_analog_ = u16(4);
    hdr_first_ = u16(6);
    hdr_last_ = u16(8);
    hdr_scale_ = f32(12);
    hdr_data_start_ = u16(16);
    hdr_rate_ = f32(20);
  }

  // ---- parameter section -----------------------------------------------------------------

  void read_parameters() {
    std::vector<std::pair<int, std::string>> groups;  // id, name
    struct Pending {
      int group;
      Param p;
    };
    std::vector<Pending> pending;
    std::size_t pos = param_start_ + 4;
    // Each record starts with: int8 name length (negative = locked), int8 id (negative =
    // group, positive = parameter of that group), the name, int16 offset from that offset
    // field to the next record (0 = last record).
    while (pos + 2 <= param_end_) {
      const int name_len = std::abs(static_cast<int>(i8(pos)));
      const int id = i8(pos + 1);
      if (name_len == 0 || id == 0) break;  // end of the records
      const std::size_t name_at = pos + 2;
      const std::size_t link_at = name_at + static_cast<std::size_t>(name_len);
      if (link_at + 2 > param_end_) fail(pos, "parameter record runs past the parameter section");
      const std::string name = upper(trim(bytes_.substr(name_at, static_cast<std::size_t>(name_len))));
      const std::string shown = text::printable(name);  // file bytes: escaped before any message
      const int link = i16(link_at);
      if (link < 0) fail(link_at, "negative offset to the next parameter record");
      const std::size_t next = link == 0 ? param_end_ : link_at + static_cast<std::size_t>(link);
      if (next > param_end_) fail(link_at, "parameter record " + shown + " points past the parameter section");
      std::size_t at = link_at + 2;

      if (id < 0) {
        groups.emplace_back(-id, name);
      } else {
        Param p;
        p.name = name;
        if (at + 2 > param_end_) fail(at, "parameter " + shown + " runs past the parameter section");
        p.type = i8(at);
        if (p.type != -1 && p.type != 1 && p.type != 2 && p.type != 4)
          fail(at, "parameter " + shown + " has invalid data type " + std::to_string(p.type));
        const std::size_t ndims = u8(at + 1);
        if (ndims > 7) fail(at + 1, "parameter " + shown + " has " + std::to_string(ndims) + " dimensions (at most 7)");
        at += 2;
        if (at + ndims > param_end_) fail(at, "parameter " + shown + " runs past the parameter section");
        p.count = 1;
        for (std::size_t d = 0; d < ndims; ++d) {
          p.dims.push_back(u8(at + d));
          p.count *= p.dims.back();  // <= 255^7 < 2^56: no overflow
        }
        at += ndims;
        p.offset = at;
        const auto elem = static_cast<std::size_t>(std::abs(p.type));
        if (p.count > (param_end_ - at) / elem)
          fail(at, "parameter " + shown + " data (" + std::to_string(p.count) +
                       " elements) run past the parameter section");
        pending.push_back({id, std::move(p)});
      }
      if (link == 0) break;
      pos = next;  // strictly increases (link >= 1, after the name): the loop terminates
    }
    for (Pending& q : pending) {
      for (const auto& [gid, gname] : groups)
        if (gid == q.group) q.p.group = gname;
      params_.push_back(std::move(q.p));
    }
  }

  const Param* find(std::string_view group, std::string_view name) const {
    for (const Param& p : params_)
      if (p.group == group && p.name == name) return &p;
    return nullptr;
  }

  std::string where_param(const Param& p) const { return p.group + ":" + p.name; }

  /// First element of a numeric parameter as a double.
  std::optional<double> number(std::string_view group, std::string_view name) const {
    const Param* p = find(group, name);
    if (!p || p->count == 0 || p->type == -1) return std::nullopt;
    switch (p->type) {
      case 1: return static_cast<double>(u8(p->offset));
      case 2: return static_cast<double>(i16(p->offset));
      default: return f32(p->offset);
    }
  }
  /// First element of an integer parameter, read as unsigned 16-bit (C3D counts are).
  std::optional<std::size_t> count(std::string_view group, std::string_view name) const {
    const Param* p = find(group, name);
    if (!p || p->count == 0 || p->type == -1) return std::nullopt;
    if (p->type == 1) return u8(p->offset);
    if (p->type == 2) return u16(p->offset);
    const double v = f32(p->offset);
    if (!(v >= 0 && v <= 65535)) fail(p->offset, where_param(*p) + " is not a valid count");
    return static_cast<std::size_t>(v);
  }
  /// A character parameter as strings: dims [len] = one string, [len, n, ...] = n... strings.
  std::vector<std::string> strings(const Param& p) const {
    std::vector<std::string> out;
    if (p.type != -1) fail(p.offset, where_param(p) + " is not a character parameter");
    if (p.dims.empty()) {
      out.emplace_back(trim(bytes_.substr(p.offset, p.count)));
      return out;
    }
    const std::size_t len = p.dims[0];
    if (len == 0) return out;
    const std::size_t n = p.count / len;
    for (std::size_t k = 0; k < n; ++k) out.emplace_back(trim(bytes_.substr(p.offset + k * len, len)));
    return out;
  }

  // ---- point data ------------------------------------------------------------------------

  /// Where and how the point data lie: header words, checked against the POINT parameters.
  struct Layout {
    std::size_t points = 0, frames = 0, analog = 0, data_start = 0;
    double scale = 0, rate = 0;
  };
  Layout layout() const {
    const std::size_t points = hdr_points_;
    if (const auto used = count("POINT", "USED"); used && *used != points)
      fail(2, "header has " + std::to_string(points) + " points but POINT:USED is " + std::to_string(*used));
    if (points == 0) fail(2, "the file has no 3D points");
    double scale = hdr_scale_;
    if (const auto s = number("POINT", "SCALE")) {
      if ((*s < 0) != (scale < 0))
        fail(12, "header scale " + std::to_string(scale) + " and POINT:SCALE " + std::to_string(*s) +
                     " disagree on the data format (negative = float)");
      scale = *s;
    }
    if (!std::isfinite(scale) || scale == 0) fail(12, "invalid scale factor " + std::to_string(scale));
    std::size_t data_start = hdr_data_start_;
    if (const auto ds = count("POINT", "DATA_START")) {
      if (data_start == 0) data_start = *ds;
      else if (*ds != data_start)
        fail(16, "header data start block " + std::to_string(data_start) + " but POINT:DATA_START is " +
                     std::to_string(*ds));
    }
    if (data_start < 2) fail(16, "invalid data start block " + std::to_string(data_start));
    double rate = hdr_rate_;
    std::string rate_where = "byte 20";  // the header's rate, unless POINT:RATE overrides it
    if (const auto r = number("POINT", "RATE")) {
      rate = *r;
      rate_where = "POINT:RATE";
    }
    // Also bounds the cycle detector's windows (seconds x rate frames): 1e12 crashed it.
    if (!plausible_fps(rate)) throw InputError(path_, rate_where, "frame rate: " + fps_out_of_range(rate));
    if (hdr_last_ < hdr_first_)
      fail(8, "last frame " + std::to_string(hdr_last_) + " is before the first frame " + std::to_string(hdr_first_));
    const std::size_t frames = static_cast<std::size_t>(hdr_last_) - hdr_first_ + 1;

    // Analog samples interleaved after each frame's points (skipped).
    std::size_t analog = hdr_analog_;
    if (analog == 0) {
      const auto aused = count("ANALOG", "USED");
      const auto arate = number("ANALOG", "RATE");
      if (aused && *aused > 0 && arate && std::isfinite(*arate) && *arate > 0) {
        const double per_frame = std::max(1.0, std::round(*arate / rate));
        if (per_frame > 65535)
          fail(find("ANALOG", "RATE")->offset,
               "ANALOG:RATE " + std::to_string(*arate) + " is absurd for a point rate of " + std::to_string(rate));
        analog = *aused * static_cast<std::size_t>(per_frame);
      }
    }

    return {points, frames, analog, data_start, scale, rate};
  }

  Joints read_points(const Layout& l, const ResolvedMarkers& rm) {
    const std::size_t points = l.points, frames = l.frames, analog = l.analog, data_start = l.data_start;
    const double scale = l.scale, rate = l.rate;
    const double to_m = units_to_metres();
    const bool z_up = read_up_axis();
    const std::vector<std::size_t> used = rm.used();  // ascending point indices
    const auto slot = [&](std::size_t point) {
      return static_cast<std::size_t>(std::lower_bound(used.begin(), used.end(), point) - used.begin());
    };

    const bool is_float = scale < 0;
    const std::size_t word = is_float ? 4 : 2;
    const std::size_t frame_bytes = (4 * points + analog) * word;  // < 2^20: no overflow
    const std::size_t data_off = (data_start - 1) * kBlock;
    const std::size_t available = bytes_.size() > data_off ? bytes_.size() - data_off : 0;
    if (frames > available / frame_bytes)
      fail(bytes_.size(), "point data truncated: " + std::to_string(frames) + " frames of " + std::to_string(points) +
                              " points" +
                              (analog ? " + " + std::to_string(analog) + " analog samples" : std::string()) + " need " +
                              std::to_string(frames * frame_bytes) + " bytes from byte " + std::to_string(data_off) +
                              ", the file has " + std::to_string(available));

    // Bounded by the file: frames <= 65535 and each frame's bytes are in the file; a frame holds
    // >= 7 points (a map may make every joint of one marker; the built-in sets need 18) of >= 8
    // bytes, so the joints and feet (456 bytes a frame) take at most 8.2x the file's size.
    Joints out;
    out.fps = rate;
    out.xyz.setZero(static_cast<Eigen::Index>(frames), 3 * kJoints);
    if (rm.has_feet) out.feet.setZero(static_cast<Eigen::Index>(frames), 12);
    constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
    const double int_scale = std::abs(scale);
    std::vector<Eigen::Vector3d> m(used.size());
    for (std::size_t f = 0; f < frames; ++f) {
      const std::size_t frame_at = data_off + f * frame_bytes;
      for (std::size_t k = 0; k < used.size(); ++k) {
        const std::size_t at = frame_at + used[k] * 4 * word;
        double x, y, z, residual;
        if (is_float) {
          x = f32(at), y = f32(at + 4), z = f32(at + 8), residual = f32(at + 12);
        } else {
          x = i16(at) * int_scale, y = i16(at + 2) * int_scale, z = i16(at + 4) * int_scale;
          residual = i16(at + 6);
        }
        auto& v = m[k];
        // Negative (or NaN) residual word: invalid in this frame; so is a non-finite float
        // coordinate (an inf bit pattern), which must not reach the joints as inf.
        if (!(residual >= 0) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
          v.setConstant(kNaN);
        } else if (z_up) {
          v = Eigen::Vector3d(x, z, -y) * to_m;
        } else {
          v = Eigen::Vector3d(x, y, z) * to_m;
        }
      }
      const auto r = static_cast<Eigen::Index>(f);
      for (int j = 0; j < kJoints; ++j) {
        const auto& pts = rm.joints[static_cast<std::size_t>(j)];
        if (pts.empty()) continue;  // derived (pelvis, neck) or by regression (hips)
        Eigen::Vector3d sum = m[slot(pts[0])];
        for (std::size_t k = 1; k < pts.size(); ++k) sum += m[slot(pts[k])];
        // One marker: itself; two: 0.5 * (a + b), bit for bit as before the marker sets.
        out.xyz.row(r).segment<3>(3 * j) = (pts.size() == 1 ? sum : sum / static_cast<double>(pts.size())).transpose();
      }
      if (rm.set->hip_regression) {
        Eigen::Vector3d back = Eigen::Vector3d::Zero();
        for (std::size_t p : rm.posterior) back += m[slot(p)];
        back /= static_cast<double>(rm.posterior.size());
        const auto hips = hip_joint_centres(m[slot(rm.lasi)], m[slot(rm.rasi)], back);
        out.xyz.row(r).segment<3>(3 * joint::LHip) = hips[0].transpose();
        out.xyz.row(r).segment<3>(3 * joint::RHip) = hips[1].transpose();
      }
      if (rm.set->anatomical) {
        const MarkerSet& ms = *rm.set;
        const auto at = [&](int j) { return Eigen::Vector3d(out.xyz.row(r).segment<3>(3 * j).transpose()); };
        const auto put = [&](int j, const Eigen::Vector3d& v) { out.xyz.row(r).segment<3>(3 * j) = v.transpose(); };
        Eigen::Vector3d back = Eigen::Vector3d::Zero();
        for (std::size_t p : rm.posterior) back += m[slot(p)];
        back /= static_cast<double>(rm.posterior.size());
        const SegmentFrame pelvis = pelvis_frame(m[slot(rm.lasi)], m[slot(rm.rasi)], back);
        const SegmentFrame thorax = thorax_frame(m[slot(rm.thorax[0])], m[slot(rm.thorax[1])],
                                                 m[slot(rm.thorax[2])], m[slot(rm.thorax[3])]);
        const auto sho = shoulder_joint_centres(at(joint::LShoulder), at(joint::RShoulder), thorax, ms.shoulder_fraction);
        put(joint::LShoulder, sho[0]);
        put(joint::RShoulder, sho[1]);
        // Medial is +z (to the right) on the left side, -z on the right.
        put(joint::LElbow, medial_joint_centre(at(joint::LElbow), sho[0], thorax.z, ms.elbow_offset));
        put(joint::RElbow, medial_joint_centre(at(joint::RElbow), sho[1], -thorax.z, ms.elbow_offset));
        const auto& lw = rm.joints[joint::LWrist];
        const auto& rw = rm.joints[joint::RWrist];
        put(joint::LWrist, wrist_joint_centre(m[slot(lw[0])], m[slot(lw[1])], at(joint::LElbow), true, ms.wrist_offset));
        put(joint::RWrist, wrist_joint_centre(m[slot(rw[0])], m[slot(rw[1])], at(joint::RElbow), false, ms.wrist_offset));
        put(joint::LKnee, medial_joint_centre(at(joint::LKnee), at(joint::LHip), pelvis.z, ms.knee_offset));
        put(joint::RKnee, medial_joint_centre(at(joint::RKnee), at(joint::RHip), -pelvis.z, ms.knee_offset));
        put(joint::LAnkle, medial_joint_centre(at(joint::LAnkle), at(joint::LKnee), pelvis.z, ms.ankle_offset));
        put(joint::RAnkle, medial_joint_centre(at(joint::RAnkle), at(joint::RKnee), -pelvis.z, ms.ankle_offset));
      }
      if (rm.has_feet)
        for (std::size_t k = 0; k < 4; ++k) out.feet.row(r).segment<3>(3 * static_cast<Eigen::Index>(k)) = m[slot(rm.feet[k])].transpose();
    }
    complete_derived_joints(out);
    return out;
  }

  double units_to_metres() const {
    const Param* p = find("POINT", "UNITS");
    if (!p) return 1e-3;  // the C3D default
    const std::vector<std::string> s = strings(*p);
    const std::string u = s.empty() ? std::string() : s[0];
    if (u == "mm") return 1e-3;
    if (u == "cm") return 1e-2;
    if (u == "m") return 1.0;
    fail(p->offset, "unsupported POINT:UNITS " + text::quoted(u) + " (mm, cm or m)");
  }

  /// True for a Z-up lab (rotated into Y-up), false for data that are Y-up already.
  bool read_up_axis() const {
    const Param* p = find("POINT", "Y_SCREEN");
    if (!p) return true;  // CMU / Vicon convention
    const std::vector<std::string> s = strings(*p);
    const std::string v = s.empty() ? std::string() : upper(s[0]);
    if (v == "+Z" || v.empty()) return true;
    if (v == "+Y") return false;
    fail(p->offset, "unsupported POINT:Y_SCREEN " + text::quoted(v) + " (up axis must be +Z or +Y)");
  }

  /// POINT:LABELS (+ LABELS2) as stored, one per point (at most `points`).
  std::vector<std::string> labels(std::size_t points) const {
    std::vector<std::string> labels;
    for (std::string_view name : {"LABELS", "LABELS2"})
      if (const Param* p = find("POINT", name)) {
        std::vector<std::string> s = strings(*p);
        labels.insert(labels.end(), s.begin(), s.end());
      }
    if (labels.empty()) throw InputError(path_, "POINT:LABELS", "no POINT:LABELS parameter");
    if (labels.size() > points) labels.resize(points);
    return labels;
  }

  std::string units_name() const {
    const Param* p = find("POINT", "UNITS");
    if (!p) return "mm";
    const std::vector<std::string> s = strings(*p);
    return s.empty() ? std::string() : s[0];
  }

  /// EVENT:CONTEXTS / LABELS / TIMES: the foot strikes and foot offs (Vicon's labels "Foot
  /// Strike" / "Foot Off", also "Heel Strike" / "Toe Off") of the Left and Right contexts; other
  /// events are skipped. TIMES is [2, n] (minutes, seconds) from the capture's frame 1; the
  /// result is relative to this file's first frame (Joints frame 0), i.e. frame = time_s x rate.
  std::vector<FileEvent> events(const Layout& l) const {
    std::vector<FileEvent> out;
    const Param* ctx = find("EVENT", "CONTEXTS");
    const Param* lab = find("EVENT", "LABELS");
    const Param* tim = find("EVENT", "TIMES");
    if (!ctx || !lab || !tim) return out;
    const std::vector<std::string> c = strings(*ctx), k = strings(*lab);
    if (tim->type != 4) fail(tim->offset, "EVENT:TIMES is not a float parameter");
    std::size_t n = std::min({c.size(), k.size(), tim->count / 2});
    if (const auto used = count("EVENT", "USED")) n = std::min(n, *used);
    const double t0 = (static_cast<double>(hdr_first_) - 1.0) / l.rate;
    for (std::size_t e = 0; e < n; ++e) {
      const std::string side = upper(c[e]), what = upper(k[e]);
      FileEvent ev;
      if (side == "LEFT") ev.side = "left";
      else if (side == "RIGHT") ev.side = "right";
      else continue;
      if (what == "FOOT STRIKE" || what == "HEEL STRIKE") ev.kind = "heel_strike";
      else if (what == "FOOT OFF" || what == "TOE OFF") ev.kind = "toe_off";
      else continue;
      const double t = 60.0 * f32(tim->offset + 8 * e) + f32(tim->offset + 8 * e + 4);
      if (!std::isfinite(t)) fail(tim->offset + 8 * e, "EVENT:TIMES holds a non-finite time");
      ev.time_s = t - t0;
      out.push_back(std::move(ev));
    }
    std::stable_sort(out.begin(), out.end(), [](const FileEvent& a, const FileEvent& b) { return a.time_s < b.time_s; });
    return out;
  }

  const std::string& path_;
  std::string_view bytes_;
  Processor proc_ = Processor::Intel;
  std::size_t param_start_ = 0, param_end_ = 0;
  std::uint16_t hdr_points_ = 0, hdr_analog_ = 0, hdr_first_ = 0, hdr_last_ = 0, hdr_data_start_ = 0;
  double hdr_scale_ = 0, hdr_rate_ = 0;
  std::vector<Param> params_;
};

}  // namespace

Joints load_c3d(const std::string& path, const std::string& marker_map) {
  if (marker_map.empty()) return load_c3d_bytes(text::read_file(path), path);
  if (is_anatomical_detection(marker_map) && !std::filesystem::exists(marker_map))
    return C3dReader(path, text::read_file(path)).read(nullptr, anatomical_detection());
  if (const MarkerSet* b = builtin_marker_set(marker_map); b && !std::filesystem::exists(marker_map))
    return load_c3d_bytes_as(text::read_file(path), path, b);
  const MarkerSet set = read_marker_map(marker_map);
  return load_c3d_bytes_as(text::read_file(path), path, &set);
}

Joints load_c3d_bytes(std::string_view bytes, const std::string& name_for_errors) {
  return C3dReader(name_for_errors, bytes).read(nullptr);
}

Joints load_c3d_bytes_as(std::string_view bytes, const std::string& name_for_errors, const MarkerSet* set) {
  return C3dReader(name_for_errors, bytes).read(set);
}

C3dInfo read_c3d_info(const std::string& path, const std::string& marker_map) {
  if (is_anatomical_detection(marker_map) && !std::filesystem::exists(marker_map)) {
    const std::string bytes = text::read_file(path);
    return C3dReader(path, bytes).info(nullptr, anatomical_detection());
  }
  std::optional<MarkerSet> set;
  if (const MarkerSet* b = builtin_marker_set(marker_map); b && !std::filesystem::exists(marker_map)) set = *b;
  else if (!marker_map.empty()) set = read_marker_map(marker_map);
  const std::string bytes = text::read_file(path);
  return C3dReader(path, bytes).info(set ? &*set : nullptr);
}

}  // namespace gaitflow
