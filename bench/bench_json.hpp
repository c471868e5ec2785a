#pragma once
// The benchmarks' machine-readable output (`--json FILE`): one JSON object
//   {"bench", "commit", "date", "machine": {"cpu", "cores"}, "params": {...},
//    "results": [{flat key: value}, ...], "checks": "ok" | what failed}
// from which scripts/bench_tables.py makes the README's and docs/performance.md's tables.
#include <oneapi/tbb/info.h>

#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <string>
#include <vector>

#include "engine/json.hpp"

namespace gaitflow::bench {

/// A flat JSON object: keys in insertion order, values numbers or strings.
class JsonRow {
 public:
  JsonRow& set(const std::string& key, double v) {
    char buf[40];
    if (std::isfinite(v)) std::snprintf(buf, sizeof buf, "%.6g", v);
    else std::snprintf(buf, sizeof buf, "null");
    fields_.emplace_back(key, buf);
    return *this;
  }
  JsonRow& set(const std::string& key, int v) { return set(key, static_cast<double>(v)); }
  JsonRow& set(const std::string& key, const std::string& v) {
    fields_.emplace_back(key, "\"" + json_escape(v) + "\"");
    return *this;
  }
  JsonRow& set(const std::string& key, const char* v) { return set(key, std::string(v)); }
  std::string str() const {
    std::string o = "{";
    for (std::size_t i = 0; i < fields_.size(); ++i)
      o += (i ? ", \"" : "\"") + json_escape(fields_[i].first) + "\": " + fields_[i].second;
    return o + "}";
  }

 private:
  std::vector<std::pair<std::string, std::string>> fields_;
};

/// The CPU's model name (/proc/cpuinfo), "unknown" elsewhere.
inline std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  return "unknown";
}

/// The source's commit (`git rev-parse --short HEAD` in the source tree), "unknown" without git.
inline std::string source_commit() {
  std::string out;
  if (FILE* p = ::popen("git -C '" GAITFLOW_SOURCE_DIR "' rev-parse --short HEAD 2>/dev/null", "r")) {
    char buf[64];
    while (std::fgets(buf, sizeof buf, p)) out += buf;
    ::pclose(p);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out.empty() ? "unknown" : out;
}

/// Now, ISO 8601 UTC.
inline std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  ::gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

/// Writes the benchmark's JSON object to `path` (nothing when empty). Returns false on failure.
inline bool write_json(const std::string& path, const std::string& bench, const JsonRow& params,
                       const std::vector<JsonRow>& results, const std::string& checks) {
  if (path.empty()) return true;
  std::ofstream out(path);
  out << "{\"bench\": \"" << json_escape(bench) << "\", \"commit\": \"" << json_escape(source_commit())
      << "\", \"date\": \"" << utc_now() << "\",\n \"machine\": {\"cpu\": \"" << json_escape(cpu_model())
      << "\", \"cores\": " << oneapi::tbb::info::default_concurrency() << "},\n \"params\": " << params.str()
      << ",\n \"results\": [\n";
  for (std::size_t i = 0; i < results.size(); ++i) out << "  " << results[i].str() << (i + 1 < results.size() ? ",\n" : "\n");
  out << " ],\n \"checks\": \"" << json_escape(checks) << "\"}\n";
  return static_cast<bool>(out);
}

}  // namespace gaitflow::bench
