// Format calibration from paired readings; see format_calibration.hpp.
#include "nodes/format_calibration.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <set>
#include <stdexcept>

#include "engine/errors.hpp"
#include "engine/json.hpp"
#include "nodes/body_model.hpp"
#include "nodes/detail/text_lines.hpp"

namespace gaitflow {
namespace {

bool measured(int j) { return j != joint::Pelvis && j != joint::Neck; }

/// Body frame of frame t (columns x, y, z); false where it is degenerate or not finite.
bool body_frame(const Joints& j, int t, Eigen::Matrix3d& f) {
  const Eigen::Vector3d z = j.at(t, joint::RHip) - j.at(t, joint::LHip);
  const Eigen::Vector3d up = j.at(t, joint::Neck) - j.at(t, joint::Pelvis);
  if (!z.allFinite() || !up.allFinite() || z.norm() < 1e-6) return false;
  const Eigen::Vector3d zn = z.normalized();
  Eigen::Vector3d y = up - up.dot(zn) * zn;
  if (y.norm() < 1e-6) return false;
  y.normalize();
  f.col(0) = y.cross(zn);
  f.col(1) = y;
  f.col(2) = zn;
  return true;
}

/// The joint a distal joint's offset follows: the proximal end of the limb ending at it (elbow:
/// shoulder, wrist: elbow, knee: hip, ankle: knee); -1 for the joints of the trunk (hips,
/// shoulders, head), whose offsets are in the body frame.
int proximal_of(int k) {
  switch (k) {
    case joint::LElbow: return joint::LShoulder;
    case joint::RElbow: return joint::RShoulder;
    case joint::LWrist: return joint::LElbow;
    case joint::RWrist: return joint::RElbow;
    case joint::LKnee: return joint::LHip;
    case joint::RKnee: return joint::RHip;
    case joint::LAnkle: return joint::LKnee;
    case joint::RAnkle: return joint::RKnee;
    default: return -1;
  }
}

/// Joint k's frame at t: the body frame for the trunk's joints; for a distal joint, y along its
/// limb (towards the proximal joint), z the body's right axis made orthogonal to it, x = y × z.
bool joint_frame(const Joints& j, int t, int k, const Eigen::Matrix3d& body, Eigen::Matrix3d& f) {
  const int p = proximal_of(k);
  if (p < 0) {
    f = body;
    return true;
  }
  const Eigen::Vector3d d = j.at(t, p) - j.at(t, k);
  if (!d.allFinite() || d.norm() < 1e-6) return false;
  const Eigen::Vector3d y = d.normalized();
  Eigen::Vector3d z = body.col(2) - body.col(2).dot(y) * y;
  if (z.norm() < 1e-6) return false;
  z.normalize();
  f.col(0) = y.cross(z);
  f.col(1) = y;
  f.col(2) = z;
  return true;
}

/// Rigid motion (R, t) from `b`'s frame to `a`'s: R a rotation about the vertical (both worlds are
/// Y-up with a level floor: a free rotation would trade a pitch of the whole body against the
/// offsets) minimising sum |R b + t - a|^2 over the measured joints of the common frames.
void register_rigid(const Joints& a, const Joints& b, Eigen::Matrix3d& R, Eigen::Vector3d& tr) {
  const int T = std::min(a.frames(), b.frames());
  Eigen::Vector3d ma = Eigen::Vector3d::Zero(), mb = Eigen::Vector3d::Zero();
  double n = 0;
  for (int t = 0; t < T; ++t)
    for (int k = 0; k < kJoints; ++k)
      if (measured(k) && a.at(t, k).allFinite() && b.at(t, k).allFinite()) {
        ma += a.at(t, k);
        mb += b.at(t, k);
        n += 1;
      }
  if (n < 3) throw DataError("format calibration: the two readings share no finite frames");
  ma /= n;
  mb /= n;
  // Yaw theta maximising sum (R(theta) q) . p over the horizontal (x, z) parts: R about Y maps
  // (x, z) to (x cos + z sin, -x sin + z cos).
  double sc = 0, ss = 0;
  for (int t = 0; t < T; ++t)
    for (int k = 0; k < kJoints; ++k)
      if (measured(k) && a.at(t, k).allFinite() && b.at(t, k).allFinite()) {
        const Eigen::Vector3d p = a.at(t, k) - ma, q = b.at(t, k) - mb;
        sc += q.x() * p.x() + q.z() * p.z();
        ss += q.z() * p.x() - q.x() * p.z();
      }
  const double th = std::atan2(ss, sc);
  R = Eigen::AngleAxisd(th, Eigen::Vector3d::UnitY()).toRotationMatrix();
  // The translation puts the pelvis on the pelvis (the gauge: a shift common to every joint is a
  // translation, not an offset; the pelvis, mean of the hips, keeps the reading's place).
  Eigen::Vector3d d = Eigen::Vector3d::Zero();
  double np = 0;
  for (int t = 0; t < T; ++t)
    if (a.at(t, joint::Pelvis).allFinite() && b.at(t, joint::Pelvis).allFinite()) {
      d += a.at(t, joint::Pelvis) - R * b.at(t, joint::Pelvis);
      np += 1;
    }
  tr = np > 0 ? Eigen::Vector3d(d / np) : Eigen::Vector3d(ma - R * mb);
}

/// One pair's offsets: register, average, three times.
std::array<Eigen::Vector3d, kJoints> pair_offsets(const Joints& amc, const Joints& other) {
  std::array<Eigen::Vector3d, kJoints> o{};
  for (auto& v : o) v.setZero();
  const int T = std::min(amc.frames(), other.frames());
  for (int iter = 0; iter < 3; ++iter) {
    Joints c = other;
    apply_joint_offsets(c, {o, {}});
    Eigen::Matrix3d R;
    Eigen::Vector3d tr;
    register_rigid(amc, c, R, tr);
    std::array<Eigen::Vector3d, kJoints> sum{};
    for (auto& v : sum) v.setZero();
    std::array<int, kJoints> cnt{};
    for (int t = 0; t < T; ++t) {
      Eigen::Matrix3d body, f;
      if (!body_frame(other, t, body)) continue;  // the frames apply_joint_offsets uses: the raw reading's
      for (int k = 0; k < kJoints; ++k) {
        if (!measured(k) || !joint_frame(other, t, k, body, f)) continue;
        const Eigen::Vector3d a = R.transpose() * (amc.at(t, k) - tr);  // the AMC joint in the reading's lab
        const Eigen::Vector3d b = other.at(t, k);
        if (!a.allFinite() || !b.allFinite()) continue;
        sum[static_cast<std::size_t>(k)] += f.transpose() * (a - b);
        ++cnt[static_cast<std::size_t>(k)];
      }
    }
    for (int k = 0; k < kJoints; ++k)
      if (cnt[static_cast<std::size_t>(k)]) o[static_cast<std::size_t>(k)] = sum[static_cast<std::size_t>(k)] / cnt[static_cast<std::size_t>(k)];
  }
  return o;
}

}  // namespace

void apply_joint_offsets(Joints& j, const JointOffsets& o) {
  const Joints raw = j;  // the frames come from the reading as loaded
  for (int t = 0; t < j.frames(); ++t) {
    Eigen::Matrix3d body, f;
    if (!body_frame(raw, t, body)) continue;
    for (int k = 0; k < kJoints; ++k)
      if (measured(k) && joint_frame(raw, t, k, body, f))
        j.xyz.row(t).segment<3>(3 * k) += (f * o.offset[static_cast<std::size_t>(k)]).transpose();
  }
  complete_derived_joints(j);
}

JointOffsets learn_joint_offsets(const std::vector<PairedReading>& pairs) {
  if (pairs.empty()) throw DataError("format calibration: no paired readings to learn from");
  JointOffsets out;
  for (auto& v : out.offset) v.setZero();
  for (const PairedReading& p : pairs) {
    const auto o = pair_offsets(*p.amc, *p.other);
    for (int k = 0; k < kJoints; ++k) out.offset[static_cast<std::size_t>(k)] += o[static_cast<std::size_t>(k)] / static_cast<double>(pairs.size());
    out.trials.push_back(p.trial);
  }
  return out;
}

FormatCalibration learn_format_calibration(const std::vector<PairedReading>& pairs) {
  FormatCalibration c;
  c.all = learn_joint_offsets(pairs);
  std::set<std::string> subjects;
  for (const auto& p : pairs) subjects.insert(p.subject);
  for (const std::string& s : subjects) {
    std::vector<PairedReading> others;
    for (const auto& p : pairs)
      if (p.subject != s) others.push_back(p);
    if (!others.empty()) c.without[s] = learn_joint_offsets(others);
  }
  return c;
}

const JointOffsets& offsets_for(const FormatCalibration& c, const std::string& subject, const std::string& file) {
  if (const auto it = c.without.find(subject); it != c.without.end()) return it->second;
  for (const std::string& t : c.all.trials)
    if (t.substr(0, t.find('_')) == subject)
      throw UsageError(file + ": this format calibration was learned from subject " + subject + "'s trial " + t +
                       " and holds no offsets learned without that subject; it cannot be applied to its readings");
  return c.all;
}

std::string format_calibration_json(const FormatCalibration& c) {
  const auto offsets = [](const JointOffsets& o, const std::string& indent) {
    std::string s = "{\n" + indent + "  \"trials\": [";
    for (std::size_t i = 0; i < o.trials.size(); ++i) s += (i ? ", \"" : "\"") + json_escape(o.trials[i]) + "\"";
    s += "],\n" + indent + "  \"offsets_m\": {";
    bool first = true;
    char buf[128];
    for (int k = 0; k < kJoints; ++k) {
      if (!measured(k)) continue;
      const auto& v = o.offset[static_cast<std::size_t>(k)];
      std::snprintf(buf, sizeof buf, "[%.6f, %.6f, %.6f]", v.x(), v.y(), v.z());
      s += std::string(first ? "\n" : ",\n") + indent + "    \"" + std::string(kJointNames[k]) + "\": " + buf;
      first = false;
    }
    return s + "\n" + indent + "  }\n" + indent + "}";
  };
  std::string s = "{\n  \"format_calibration\": \"" + json_escape(c.format) + "\",\n  \"markers\": \"" +
                  json_escape(c.markers) +
                  "\",\n  \"frame\": \"x anterior, y up, z right: z = right hip - left hip, y = pelvis to neck\",\n"
                  "  \"all\": " + offsets(c.all, "  ") + ",\n  \"without\": {";
  bool first = true;
  for (const auto& [subj, o] : c.without) {
    s += std::string(first ? "\n" : ",\n") + "    \"" + json_escape(subj) + "\": " + offsets(o, "    ");
    first = false;
  }
  return s + (c.without.empty() ? "}\n}\n" : "\n  }\n}\n");
}

FormatCalibration parse_format_calibration(const std::string& text, const std::string& name) {
  JsonValue doc;
  try {
    doc = parse_json(text);
  } catch (const std::invalid_argument& e) {
    throw InputError(name, "", std::string("not a JSON format calibration: ") + e.what());
  }
  const auto bad = [&](const std::string& what) { return InputError(name, "", what + " (written by compare-formats --write-calibration)"); };
  if (doc.kind != JsonValue::Kind::Object || !doc.get("format_calibration")) throw bad("not a format calibration");
  FormatCalibration c;
  const JsonValue* f = doc.get("format_calibration");
  if (f->kind != JsonValue::Kind::String) throw bad("format_calibration: a string");
  c.format = f->string;
  if (const JsonValue* m = doc.get("markers"); m && m->kind == JsonValue::Kind::String) c.markers = m->string;
  const auto offsets = [&](const JsonValue& v, const std::string& where) {
    JointOffsets o;
    for (auto& x : o.offset) x.setZero();
    const JsonValue* tr = v.get("trials");
    const JsonValue* off = v.get("offsets_m");
    if (v.kind != JsonValue::Kind::Object || !tr || tr->kind != JsonValue::Kind::Array || !off ||
        off->kind != JsonValue::Kind::Object)
      throw bad(where + ": needs trials and offsets_m");
    for (const JsonValue& t : tr->items) {
      if (t.kind != JsonValue::Kind::String) throw bad(where + ".trials: strings");
      o.trials.push_back(t.string);
    }
    if (o.trials.empty()) throw bad(where + ".trials: empty");
    for (const auto& [jn, jv] : off->members) {
      int k = -1;
      for (int i = 0; i < kJoints; ++i)
        if (kJointNames[i] == jn && measured(i)) k = i;
      if (k < 0) throw bad(where + ".offsets_m: unknown joint " + text::quoted(jn));
      if (jv.kind != JsonValue::Kind::Array || jv.items.size() != 3) throw bad(where + ".offsets_m." + jn + ": [x, y, z]");
      for (int d = 0; d < 3; ++d) {
        const JsonValue& n = jv.items[static_cast<std::size_t>(d)];
        if (n.kind != JsonValue::Kind::Number || !std::isfinite(n.number) || std::abs(n.number) > 0.5)
          throw bad(where + ".offsets_m." + jn + ": finite numbers within 0.5 m");
        o.offset[static_cast<std::size_t>(k)][d] = n.number;
      }
    }
    return o;
  };
  const JsonValue* all = doc.get("all");
  if (!all) throw bad("no \"all\" offsets");
  c.all = offsets(*all, "all");
  if (const JsonValue* w = doc.get("without")) {
    if (w->kind != JsonValue::Kind::Object) throw bad("without: an object of subject -> offsets");
    for (const auto& [s, v] : w->members) c.without[s] = offsets(v, "without." + s);
  }
  return c;
}

FormatCalibration read_format_calibration(const std::string& path) {
  return parse_format_calibration(text::read_file(path, 1 << 20), path);
}

}  // namespace gaitflow
