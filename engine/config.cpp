#include "engine/config.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <regex>
#include <set>

#include "engine/errors.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace {

bool looks_like_data_dir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p / "asfamc", ec) || fs::is_directory(p / "bvh", ec) || fs::is_directory(p / "c3d", ec);
}

const std::regex& trial_id_re() {
  static const std::regex re("^([0-9]{2,3})_([0-9]{2,3})$");
  return re;
}

int subject_of(const std::string& id) { return std::stoi(id.substr(0, id.find('_'))); }
std::string subject_dir(const std::string& id) { return id.substr(0, id.find('_')); }

}  // namespace

std::string resolve_data_dir(const std::string& cli_value) {
  std::vector<std::string> tried;
  auto accept = [&](const fs::path& p) {
    tried.push_back(p.string());
    return looks_like_data_dir(p);
  };
  if (!cli_value.empty()) {
    if (accept(cli_value)) return fs::absolute(cli_value).string();
    throw UsageError("--data " + cli_value + ": not a CMU data directory (expected asfamc/, bvh/ or c3d/ inside)");
  }
  if (const char* env = std::getenv("GAITFLOW_DATA"); env && *env) {
    if (accept(env)) return fs::absolute(env).string();
    throw UsageError(std::string("GAITFLOW_DATA=") + env +
                     ": not a CMU data directory (expected asfamc/, bvh/ or c3d/ inside)");
  }
  for (const char* p : {"data/cmu", "../shared/data/cmu"})
    if (accept(p)) return fs::canonical(p).string();
  std::string msg = "no CMU data found (tried";
  for (auto& t : tried) msg += " " + t;
  msg += "); pass --data DIR or set GAITFLOW_DATA (see README: Getting the data)";
  throw UsageError(msg);
}

const std::vector<std::string>& paper_trials() {
  static const std::vector<std::string> list = [] {
    std::vector<std::string> v;
    auto add = [&](int s, std::initializer_list<int> trials) {
      for (int t : trials) {
        char buf[16];
        std::snprintf(buf, sizeof buf, "%02d_%02d", s, t);
        v.emplace_back(buf);
      }
    };
    add(2, {1, 2});
    add(5, {1});
    add(7, {1, 2, 3, 6, 7, 8, 9, 10, 11});
    add(8, {1, 2, 3, 6, 9, 10});
    add(12, {3});
    add(16, {15, 16, 21, 22, 31, 32, 47});
    add(35, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 28, 29, 30, 31, 32, 33, 34});
    add(38, {1, 2});
    add(39, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 13, 14});
    add(43, {1});
    add(49, {1});
    add(55, {4});
    return v;
  }();
  return list;
}

std::vector<std::string> select_trials(const std::string& value, const std::string& data_dir) {
  if (value == "paper") return paper_trials();
  std::vector<std::string> out;
  if (value == "all") {
    std::set<std::string> ids;
    for (const char* fmt : {"asfamc", "bvh", "c3d"}) {
      fs::path root = fs::path(data_dir) / fmt;
      std::error_code ec;
      if (!fs::is_directory(root, ec)) continue;
      for (auto& e : fs::recursive_directory_iterator(root)) {
        if (!e.is_regular_file()) continue;
        std::string stem = e.path().filename().string();
        stem = stem.substr(0, stem.find('.'));
        if (std::regex_match(stem, trial_id_re())) ids.insert(stem);
      }
    }
    out.assign(ids.begin(), ids.end());
    if (out.empty()) throw DataError("no trials found under " + data_dir);
    return out;
  }
  std::size_t pos = 0;
  while (pos <= value.size()) {
    std::size_t comma = value.find(',', pos);
    std::string id = value.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    if (!std::regex_match(id, trial_id_re()))
      throw UsageError("--trials: '" + id + "' is not a trial id SS_TT (or 'paper', 'all')");
    out.push_back(id);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return out;
}

std::vector<std::string> trial_paths_tried(const std::string& id, const std::string& data_dir, Format format) {
  const std::string ss = subject_dir(id);
  const fs::path root(data_dir);
  std::vector<std::string> out;
  if (format == Format::Auto || format == Format::Amc) {
    out.push_back((root / "asfamc" / ss / (id + ".amc")).string());
    out.push_back((root / "asfamc" / ss / (ss + ".asf")).string());
  }
  if (format == Format::Auto || format == Format::Bvh) out.push_back((root / "bvh" / ss / (id + ".bvh")).string());
  if (format == Format::Auto || format == Format::C3d) out.push_back((root / "c3d" / ss / (id + ".c3d")).string());
  return out;
}

std::optional<TrialSpec> find_trial(const std::string& id, const std::string& data_dir, Format format) {
  TrialSpec t;
  t.id = id;
  t.subject = subject_of(id);
  const std::string ss = subject_dir(id);
  const fs::path root(data_dir);
  auto try_amc = [&] {
    fs::path amc = root / "asfamc" / ss / (id + ".amc");
    fs::path asf = root / "asfamc" / ss / (ss + ".asf");
    if (!fs::exists(amc) || !fs::exists(asf)) return false;
    t.path = amc.string();
    t.skeleton = asf.string();
    t.format = Format::Amc;
    return true;
  };
  auto try_file = [&](const char* dir, const char* ext, Format f) {
    fs::path p = root / dir / ss / (id + ext);
    if (!fs::exists(p)) return false;
    t.path = p.string();
    t.format = f;
    return true;
  };
  bool found = false;
  switch (format) {
    case Format::Auto:
      found = try_amc() || try_file("bvh", ".bvh", Format::Bvh) || try_file("c3d", ".c3d", Format::C3d);
      break;
    case Format::Amc: found = try_amc(); break;
    case Format::Bvh: found = try_file("bvh", ".bvh", Format::Bvh); break;
    case Format::C3d: found = try_file("c3d", ".c3d", Format::C3d); break;
  }
  if (!found) return std::nullopt;
  return t;
}

TrialSpec locate_trial(const std::string& id, const std::string& data_dir, Format format) {
  if (auto t = find_trial(id, data_dir, format)) return *t;
  const std::string ss = subject_dir(id);
  throw DataError("trial " + id + ": no " + (format == Format::Auto ? std::string("motion") : format_name(format)) +
                  " file under " + data_dir + " (expected e.g. asfamc/" + ss + "/" + id + ".amc with asfamc/" + ss +
                  "/" + ss + ".asf)");
}

std::vector<TrialSpec> locate_trials(const std::vector<std::string>& ids, const std::string& data_dir, Format format,
                                     bool skip_missing, std::vector<std::string>* skipped) {
  std::vector<TrialSpec> found;
  std::vector<std::string> missing;
  for (const auto& id : ids) {
    if (auto t = find_trial(id, data_dir, format)) found.push_back(*t);
    else missing.push_back(id);
  }
  if (skipped) *skipped = missing;
  if (missing.empty() || (skip_missing && !found.empty())) return found;
  const std::string what = format == Format::Auto ? std::string("motion") : format_name(format);
  std::string msg = std::to_string(missing.size()) + " of " + std::to_string(ids.size()) + " trials have no " + what +
                    " file under " + data_dir + ":";
  for (const auto& id : missing) {
    msg += "\n  " + id + ": tried";
    const auto tried = trial_paths_tried(id, data_dir, format);
    for (std::size_t k = 0; k < tried.size(); ++k) msg += (k ? ", " : " ") + tried[k];
  }
  msg += format == Format::Amc || format == Format::Auto ? "\n(an AMC trial needs both its .amc and its subject's .asf)"
                                                         : "";
  msg += skip_missing ? "\nnone of the trials was found" : "\n--skip-missing ingests the others without them";
  throw DataError(msg);
}

TrialSpec trial_from_path(const std::string& path, Format format) {
  fs::path p(path);
  if (!fs::is_regular_file(p)) throw DataError(path + ": no such file");
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  TrialSpec t;
  t.path = p.string();
  std::string stem = p.filename().string();
  stem = stem.substr(0, stem.find('.'));
  t.id = stem;
  if (std::regex_match(stem, trial_id_re())) t.subject = subject_of(stem);
  t.format = format;
  if (format == Format::Auto) {
    if (ext == ".amc") t.format = Format::Amc;
    else if (ext == ".bvh") t.format = Format::Bvh;
    else if (ext == ".c3d") t.format = Format::C3d;
    else throw UsageError(path + ": cannot tell the format from the extension; pass --format");
  }
  if (t.format == Format::Amc) {
    fs::path asf = p.parent_path() / (stem.substr(0, stem.find('_')) + ".asf");
    if (!fs::exists(asf)) {
      std::vector<fs::path> found;
      for (auto& e : fs::directory_iterator(p.parent_path().empty() ? "." : p.parent_path()))
        if (e.path().extension() == ".asf") found.push_back(e.path());
      if (found.size() != 1) throw DataError(path + ": no skeleton (.asf) beside it (looked for " + asf.string() + ")");
      asf = found.front();
    }
    t.skeleton = asf.string();
  }
  return t;
}

std::size_t env_count(const char* name, std::size_t fallback) {
  const char* e = std::getenv(name);
  if (e == nullptr || *e == '\0') return fallback;
  char* end = nullptr;
  errno = 0;
  const unsigned long long v = std::strtoull(e, &end, 10);
  if (end == e || *end != '\0' || v < 1 || errno == ERANGE || *e == '-')
    throw UsageError(std::string(name) + " must be a whole number >= 1, not '" + e + "'");
  return static_cast<std::size_t>(v);
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (true) {
    const std::size_t c = s.find(sep, pos);
    out.push_back(s.substr(pos, c == std::string::npos ? std::string::npos : c - pos));
    if (c == std::string::npos) break;
    pos = c + 1;
  }
  return out;
}

std::string subject_name(int subject) {
  char name[16];
  std::snprintf(name, sizeof name, "%02d", subject);
  return name;
}

std::string key_number(double v) {
  char buf[40];
  if (v == std::floor(v) && std::fabs(v) < 1e15) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
  }
  for (int prec = 1; prec <= 17; ++prec) {  // shortest text that reads back exactly
    std::snprintf(buf, sizeof buf, "%.*g", prec, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

}  // namespace gaitflow
