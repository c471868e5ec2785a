#pragma once
// The JSON every benchmark writes with --json FILE (one object):
//   {"bench": NAME, "commit": short sha or "unknown", "date": ISO 8601 UTC,
//    "machine": {"cpu": model name, "cores": N}, "params": {...}, "results": [{...}, ...],
//    "checks": "ok" or what failed}
// Values are numbers or strings; results rows are flat so that a script can tabulate them.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "engine/json.hpp"

namespace gaitflow::bench {

/// One flat JSON object: keys in insertion order, values numbers or strings.
class JsonRow {
 public:
  JsonRow& set(const std::string& key, double v) { return add(key, number(v)); }
  JsonRow& set(const std::string& key, int v) { return add(key, std::to_string(v)); }
  JsonRow& set(const std::string& key, long long v) { return add(key, std::to_string(v)); }
  JsonRow& set(const std::string& key, std::size_t v) { return add(key, std::to_string(v)); }
  JsonRow& set(const std::string& key, const std::string& v) { return add(key, "\"" + json_escape(v) + "\""); }
  JsonRow& set(const std::string& key, const char* v) { return set(key, std::string(v)); }
  std::string str() const {
    std::string o = "{";
    for (std::size_t i = 0; i < items_.size(); ++i)
      o += (i ? ", \"" : "\"") + json_escape(items_[i].first) + "\": " + items_[i].second;
    return o + "}";
  }

 private:
  static std::string number(double v) {
    if (!std::isfinite(v)) return "null";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v);
    return buf;
  }
  JsonRow& add(const std::string& key, std::string v) {
    items_.emplace_back(key, std::move(v));
    return *this;
  }
  std::vector<std::pair<std::string, std::string>> items_;
};

/// `git rev-parse --short HEAD` of the source tree, or "unknown".
inline std::string git_commit(const char* source_dir) {
  const std::string cmd = std::string("git -C '") + source_dir + "' rev-parse --short HEAD 2>/dev/null";
  std::string out;
  if (FILE* p = popen(cmd.c_str(), "r")) {
    char buf[64];
    while (std::fgets(buf, sizeof buf, p)) out += buf;
    pclose(p);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out.empty() ? "unknown" : out;
}

/// The first "model name" of /proc/cpuinfo, or "unknown".
inline std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  return "unknown";
}

inline std::string utc_now_iso8601() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

/// Writes the benchmark's JSON object to `path`; false when the file cannot be written.
inline bool write_bench_json(const std::string& path, const std::string& bench, const char* source_dir,
                             const JsonRow& params, const std::vector<JsonRow>& results, const std::string& checks) {
  std::ofstream out(path);
  if (!out) return false;
  JsonRow machine;
  machine.set("cpu", cpu_model()).set("cores", static_cast<int>(std::thread::hardware_concurrency()));
  out << "{\"bench\": \"" << json_escape(bench) << "\", \"commit\": \"" << json_escape(git_commit(source_dir))
      << "\", \"date\": \"" << utc_now_iso8601() << "\",\n \"machine\": " << machine.str()
      << ",\n \"params\": " << params.str() << ",\n \"results\": [";
  for (std::size_t i = 0; i < results.size(); ++i) out << (i ? ",\n  " : "\n  ") << results[i].str();
  out << "\n ],\n \"checks\": \"" << json_escape(checks) << "\"}\n";
  return static_cast<bool>(out);
}

}  // namespace gaitflow::bench
