// C3D marker sets; see c3d_markers.hpp.
#include "nodes/c3d_markers.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <limits>
#include <stdexcept>

#include "engine/errors.hpp"
#include "engine/json.hpp"
#include "nodes/body_model.hpp"
#include "nodes/detail/text_lines.hpp"

namespace gaitflow {
namespace {

std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

/// A label as compared: "subject:LFHD " -> "LFHD".
std::string marker_key(std::string_view l) {
  if (const std::size_t colon = l.rfind(':'); colon != std::string_view::npos) l.remove_prefix(colon + 1);
  while (!l.empty() && (l.front() == ' ' || l.front() == '\0')) l.remove_prefix(1);
  while (!l.empty() && (l.back() == ' ' || l.back() == '\0')) l.remove_suffix(1);
  return upper(std::string(l));
}

MarkerSet cmu_like(std::string name) {
  MarkerSet s;
  s.name = std::move(name);
  s.joints[joint::Head] = {"LFHD", "RFHD"};
  s.joints[joint::LShoulder] = {"LSHO"};
  s.joints[joint::RShoulder] = {"RSHO"};
  s.joints[joint::LElbow] = {"LELB"};
  s.joints[joint::RElbow] = {"RELB"};
  s.joints[joint::LWrist] = {"LWRA", "LWRB"};
  s.joints[joint::RWrist] = {"RWRA", "RWRB"};
  s.joints[joint::LKnee] = {"LKNE"};
  s.joints[joint::RKnee] = {"RKNE"};
  s.joints[joint::LAnkle] = {"LANK"};
  s.joints[joint::RAnkle] = {"RANK"};
  return s;
}

/// The markers of `set` that `have` lacks (the first posterior option counted when none fits).
std::vector<std::string> missing(const MarkerSet& set, const std::vector<std::string>& have) {
  const auto has = [&](const std::string& m) { return std::find(have.begin(), have.end(), m) != have.end(); };
  std::vector<std::string> out;
  const auto need = [&](const std::string& m) {
    if (!has(m) && std::find(out.begin(), out.end(), m) == out.end()) out.push_back(m);
  };
  for (const auto& j : set.joints)
    for (const auto& m : j) need(m);
  if (set.hip_regression) {
    need(set.left_asis);
    need(set.right_asis);
    const bool any = std::any_of(set.posterior.begin(), set.posterior.end(),
                                 [&](const auto& opt) { return std::all_of(opt.begin(), opt.end(), has); });
    if (!any && !set.posterior.empty()) {
      std::string alt;
      for (const auto& opt : set.posterior) {
        std::string o;
        for (const auto& m : opt) o += (o.empty() ? "" : "+") + m;
        alt += (alt.empty() ? "" : " or ") + o;
      }
      out.push_back(alt);
    }
  }
  if (set.anatomical)
    for (const auto& m : set.thorax) need(m);
  if (set.feet_required)
    for (const auto& m : set.feet) need(m);
  return out;
}

std::string join(const std::vector<std::string>& v, const std::string& sep = ", ") {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

}  // namespace

const MarkerSet& cmu_marker_set() {
  static const MarkerSet s = [] {
    MarkerSet m = cmu_like("CMU");
    m.joints[joint::LHip] = {"LFWT", "LBWT"};
    m.joints[joint::RHip] = {"RFWT", "RBWT"};
    return m;
  }();
  return s;
}

const MarkerSet& cmu_anatomical_marker_set() {
  static const MarkerSet s = [] {
    MarkerSet m = cmu_like("CMU anatomical");
    m.joints[joint::Head] = {"LFHD", "RFHD", "LBHD", "RBHD"};
    m.hip_regression = true;
    m.left_asis = "LFWT";
    m.right_asis = "RFWT";
    m.posterior = {{"LBWT", "RBWT"}};
    m.anatomical = true;
    return m;
  }();
  return s;
}

const MarkerSet* builtin_marker_set(const std::string& name) {
  const std::string n = upper(name);
  if (n == "CMU-ANATOMICAL") return &cmu_anatomical_marker_set();
  if (n == "CMU") return &cmu_marker_set();
  if (n == "PLUGIN-GAIT") return &plugin_gait_marker_set();
  return nullptr;
}

bool is_anatomical_detection(const std::string& name) { return upper(name) == "ANATOMICAL"; }

std::vector<const MarkerSet*> anatomical_detection() {
  return {&cmu_anatomical_marker_set(), &cmu_marker_set(), &plugin_gait_marker_set()};
}

const MarkerSet& plugin_gait_marker_set() {
  static const MarkerSet s = [] {
    MarkerSet m = cmu_like("Plug-in Gait");
    m.hip_regression = true;
    return m;
  }();
  return s;
}

std::vector<std::size_t> ResolvedMarkers::used() const {
  std::vector<std::size_t> u;
  for (const auto& j : joints) u.insert(u.end(), j.begin(), j.end());
  if (set && set->hip_regression) {
    u.push_back(lasi);
    u.push_back(rasi);
    u.insert(u.end(), posterior.begin(), posterior.end());
  }
  if (set && set->anatomical) u.insert(u.end(), thorax.begin(), thorax.end());
  if (has_feet) u.insert(u.end(), feet.begin(), feet.end());
  std::sort(u.begin(), u.end());
  u.erase(std::unique(u.begin(), u.end()), u.end());
  return u;
}

ResolvedMarkers resolve_markers(const std::vector<std::string>& labels, const MarkerSet* set, const std::string& file) {
  if (set) return resolve_markers_among(labels, {set}, file);
  return resolve_markers_among(labels, {&cmu_marker_set(), &plugin_gait_marker_set()}, file);
}

ResolvedMarkers resolve_markers_among(const std::vector<std::string>& labels,
                                      const std::vector<const MarkerSet*>& candidates, const std::string& file) {
  const bool named = candidates.size() == 1;
  std::vector<std::string> have;
  have.reserve(labels.size());
  for (const auto& l : labels) have.push_back(marker_key(l));
  const MarkerSet* chosen = nullptr;
  std::string lacks;
  for (const MarkerSet* c : candidates) {
    const std::vector<std::string> m = missing(*c, have);
    if (m.empty()) {
      chosen = c;
      break;
    }
    lacks += "; the " + c->name + " set needs " + join(m) + " (missing)";
  }
  if (!chosen) {
    std::vector<std::string> shown;
    for (const auto& h : have) shown.push_back(text::printable(h, 32));
    throw DataError(file + ": POINT:LABELS: no marker set fits this file's " + std::to_string(have.size()) +
                    " markers (" + (shown.empty() ? "none" : join(shown, " ")) + ")" + lacks +
                    (named ? "" : "; name the markers of every joint in a map file: ingest --markers map.json "
                                "(docs/data.md)"));
  }
  const auto index = [&](const std::string& m) {  // first point with that label
    return static_cast<std::size_t>(std::find(have.begin(), have.end(), m) - have.begin());
  };
  ResolvedMarkers r;
  r.set = chosen;
  for (int j = 0; j < kJoints; ++j)
    for (const auto& m : chosen->joints[static_cast<std::size_t>(j)])
      r.joints[static_cast<std::size_t>(j)].push_back(index(m));
  if (chosen->hip_regression) {
    r.lasi = index(chosen->left_asis);
    r.rasi = index(chosen->right_asis);
    for (const auto& opt : chosen->posterior)
      if (std::all_of(opt.begin(), opt.end(),
                      [&](const std::string& m) { return std::find(have.begin(), have.end(), m) != have.end(); })) {
        for (const auto& m : opt) r.posterior.push_back(index(m));
        break;
      }
  }
  if (chosen->anatomical)
    for (std::size_t k = 0; k < 4; ++k) r.thorax[k] = index(chosen->thorax[k]);
  r.has_feet = std::all_of(chosen->feet.begin(), chosen->feet.end(), [&](const std::string& m) {
    return !m.empty() && std::find(have.begin(), have.end(), m) != have.end();
  });
  if (r.has_feet)
    for (std::size_t k = 0; k < 4; ++k) r.feet[k] = index(chosen->feet[k]);
  return r;
}

std::array<Eigen::Vector3d, 2> hip_joint_centres(const Eigen::Vector3d& lasi, const Eigen::Vector3d& rasi,
                                                 const Eigen::Vector3d& mid_psis) {
  const Eigen::Vector3d origin = 0.5 * (lasi + rasi);
  const Eigen::Vector3d z = (rasi - lasi).normalized();
  const Eigen::Vector3d back = origin - mid_psis;              // points anterior
  const Eigen::Vector3d x = (back - back.dot(z) * z).normalized();  // anterior, orthogonal to z
  const Eigen::Vector3d y = z.cross(x);                          // superior
  const double pw = (rasi - lasi).norm(), pd = back.dot(x);
  const double hx = -0.24 * pd - 0.0099, hy = -0.30 * pw - 0.0109, hz = 0.33 * pw + 0.0073;
  return {origin + hx * x + hy * y - hz * z, origin + hx * x + hy * y + hz * z};
}

MarkerSet parse_marker_map(const std::string& text, const std::string& name) {
  JsonValue doc;
  try {
    doc = parse_json(text);
  } catch (const std::invalid_argument& e) {
    throw InputError(name, "", std::string("not a JSON marker map: ") + e.what());
  }
  const auto bad = [&](const std::string& what) -> InputError {
    return InputError(name, "", what + " (the map format: docs/data.md)");
  };
  if (doc.kind != JsonValue::Kind::Object) throw bad("a marker map is a JSON object");
  // A member's markers: "LSHO" or ["LWRA", "LWRB"].
  const auto markers = [&](const std::string& key, const JsonValue& v) {
    std::vector<std::string> out;
    if (v.kind == JsonValue::Kind::String) out.push_back(v.string);
    else if (v.kind == JsonValue::Kind::Array)
      for (const JsonValue& i : v.items) {
        if (i.kind != JsonValue::Kind::String) throw bad(key + ": marker names are strings");
        out.push_back(i.string);
      }
    else throw bad(key + ": give a marker name or a list of marker names");
    for (auto& m : out) {
      m = marker_key(m);
      if (m.empty()) throw bad(key + ": an empty marker name");
    }
    if (out.empty()) throw bad(key + ": no markers");
    return out;
  };
  const auto one = [&](const std::string& key, const JsonValue& v) {
    const auto m = markers(key, v);
    if (m.size() != 1) throw bad(key + ": exactly one marker");
    return m[0];
  };
  MarkerSet s;
  s.name = name;
  s.feet = {"", "", "", ""};
  for (const auto& [key, v] : doc.members) {
    if (key == "name") {
      if (v.kind != JsonValue::Kind::String) throw bad("name: a string");
      s.name = v.string;
    } else if (key == "joints") {
      if (v.kind != JsonValue::Kind::Object) throw bad("joints: an object of joint name -> markers");
      for (const auto& [jn, jv] : v.members) {
        const auto it = std::find(kJointNames.begin(), kJointNames.end(), jn);
        if (it == kJointNames.end() || jn == "pelvis" || jn == "neck")
          throw bad("joints: unknown joint " + text::quoted(jn) +
                    " (head, left_/right_shoulder, _elbow, _wrist, _hip, _knee, _ankle; pelvis and neck are the "
                    "means of the hips and of the shoulders)");
        s.joints[static_cast<std::size_t>(it - kJointNames.begin())] = markers("joints." + jn, jv);
      }
    } else if (key == "hip_regression") {
      if (v.kind != JsonValue::Kind::Object) throw bad("hip_regression: an object");
      s.hip_regression = true;
      s.posterior.clear();
      bool asis_l = false, asis_r = false;
      for (const auto& [hk, hv] : v.members) {
        if (hk == "method") {
          if (hv.kind != JsonValue::Kind::String || hv.string != "harrington2007")
            throw bad("hip_regression.method: only \"harrington2007\"");
        } else if (hk == "left_asis") s.left_asis = one("hip_regression.left_asis", hv), asis_l = true;
        else if (hk == "right_asis") s.right_asis = one("hip_regression.right_asis", hv), asis_r = true;
        else if (hk == "posterior") s.posterior.push_back(markers("hip_regression.posterior", hv));
        else throw bad("hip_regression: unknown member " + text::quoted(hk));
      }
      if (!asis_l || !asis_r || s.posterior.empty())
        throw bad("hip_regression: needs left_asis, right_asis and posterior");
    } else if (key == "feet") {
      if (v.kind != JsonValue::Kind::Object) throw bad("feet: an object");
      static constexpr std::array<std::string_view, 4> kFeet{"left_heel", "left_toe", "right_heel", "right_toe"};
      for (const auto& [fk, fv] : v.members) {
        const auto it = std::find(kFeet.begin(), kFeet.end(), fk);
        if (it == kFeet.end()) throw bad("feet: unknown member " + text::quoted(fk) + " (left_heel, left_toe, ...)");
        s.feet[static_cast<std::size_t>(it - kFeet.begin())] = one("feet." + fk, fv);
      }
      if (std::any_of(s.feet.begin(), s.feet.end(), [](const std::string& m) { return m.empty(); }))
        throw bad("feet: name all four of left_heel, left_toe, right_heel, right_toe");
      s.feet_required = true;
    } else {
      throw bad("unknown member " + text::quoted(key) + " (name, joints, hip_regression, feet)");
    }
  }
  for (int j = 0; j < kJoints; ++j) {
    if (j == joint::Pelvis || j == joint::Neck) continue;
    const bool hip = j == joint::LHip || j == joint::RHip;
    const bool given = !s.joints[static_cast<std::size_t>(j)].empty();
    if (hip && s.hip_regression) {
      if (given) throw bad("joints." + std::string(kJointNames[j]) + ": given, and hips by hip_regression");
    } else if (!given) {
      throw bad("joints." + std::string(kJointNames[j]) + ": missing (every joint needs its markers)");
    }
  }
  return s;
}

MarkerSet read_marker_map(const std::string& path) { return parse_marker_map(text::read_file(path, 1 << 20), path); }

}  // namespace gaitflow
