// The sweep's grid (pipelines/sweep.hpp): parsing `--grid`, its points, and their descriptions.
#include "pipelines/sweep.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <string>

#include "engine/config.hpp"
#include "engine/errors.hpp"

namespace gaitflow {

// --- grid --------------------------------------------------------------------------------------

namespace {

bool is_categorical(const std::string& name) {
  return name == "boundary" || name == "covariance" || name == "pca_scope" || name == "holdout";
}
bool is_integer(const std::string& name) { return name == "D" || name == "b" || name == "F" || name == "d"; }

std::string canonical_name(const std::string& raw) {
  if (raw == "frames") return "F";
  if (raw == "pca-scope") return "pca_scope";
  for (const char* p : kGridParameters)
    if (raw == p) return raw;
  return "";
}

double parse_number(const std::string& name, const std::string& text) {
  if (text.empty()) throw UsageError("--grid: " + name + ": empty value");
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(v))
    throw UsageError("--grid: " + name + ": '" + text + "' is not a number");
  return v;
}

/// Rounds to 12 significant digits, so 0:0.1:0.01 gives 0.07, not 0.07000000000000001.
double round12(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.12g", v);
  return std::strtod(buf, nullptr);
}

/// Throws parse_enum's UsageError ("--grid: covariance must be pca, model or action, not 'x'").
void check_category(const std::string& name, const std::string& v) {
  const std::string what = "--grid: " + name;
  if (name == "boundary") parse_enum(kBoundaryNames, v, what);
  else if (name == "covariance") parse_enum(kCovarianceNames, v, what);
  else if (name == "pca_scope") parse_enum(kPcaScopeNames, v, what);
  else if (name == "holdout") parse_enum(kHoldoutNames, v, what);
}

}  // namespace

std::size_t Grid::points() const {
  std::size_t n = 1;
  for (const auto& a : axes) n *= a.size();
  return n;
}

std::string Grid::canonical() const {
  std::string s;
  for (const auto& a : axes) {
    s += (s.empty() ? "" : " ") + a.name + "=";
    for (std::size_t k = 0; k < a.size(); ++k)
      s += (k ? "," : "") + (a.numbers.empty() ? a.names[k] : key_number(a.numbers[k]));
  }
  return s;
}

Grid parse_grid(const std::string& text) {
  std::map<std::string, GridAxis> axes;
  std::string token;
  std::vector<std::string> tokens;
  for (char c : text + " ") {
    if (c == ' ' || c == '\t' || c == '\n') {
      if (!token.empty()) tokens.push_back(token);
      token.clear();
    } else {
      token += c;
    }
  }
  for (const auto& tok : tokens) {
    const std::size_t eq = tok.find('=');
    if (eq == std::string::npos || eq == 0)
      throw UsageError("--grid: '" + tok + "' is not name=values (e.g. mu=0,0.01 or alpha=0:4:1)");
    const std::string raw = tok.substr(0, eq), values = tok.substr(eq + 1);
    const std::string name = canonical_name(raw);
    if (name.empty()) {
      std::string list;
      for (const char* p : kGridParameters) list += (list.empty() ? "" : ", ") + std::string(p);
      throw UsageError("--grid: unknown parameter '" + raw + "' (parameters: " + list + ")");
    }
    if (axes.count(name)) throw UsageError("--grid: parameter " + name + " given twice");
    if (values.empty()) throw UsageError("--grid: " + name + ": empty list of values");
    GridAxis axis;
    axis.name = name;
    std::set<double> seen;
    for (const auto& item : split(values, ',')) {
      if (item.empty()) throw UsageError("--grid: " + name + ": empty value in '" + values + "'");
      if (is_categorical(name)) {
        check_category(name, item);
        if (std::find(axis.names.begin(), axis.names.end(), item) != axis.names.end())
          throw UsageError("--grid: " + name + ": value " + item + " listed twice");
        axis.names.push_back(item);
        continue;
      }
      std::vector<double> vals;
      if (item.find(':') != std::string::npos) {
        const auto parts = split(item, ':');
        if (parts.size() != 3) throw UsageError("--grid: " + name + ": range '" + item + "' must be start:stop:step");
        const double a = parse_number(name, parts[0]), z = parse_number(name, parts[1]),
                     step = parse_number(name, parts[2]);
        if (step <= 0) throw UsageError("--grid: " + name + ": range '" + item + "' needs a step > 0");
        if (a > z) throw UsageError("--grid: " + name + ": range '" + item + "' is inverted (start > stop)");
        const double span = (z - a) / step;
        if (!(span < static_cast<double>(kMaxAxisValues)))  // n = floor(span) + 1 values
          throw UsageError("--grid: " + name + ": range '" + item + "' has too many values");
        const auto n = static_cast<std::size_t>(std::floor(span + 1e-9 * std::max(1.0, span))) + 1;
        for (std::size_t k = 0; k < n; ++k) vals.push_back(round12(a + static_cast<double>(k) * step));
      } else {
        vals.push_back(parse_number(name, item));
      }
      for (double v : vals) {
        if (is_integer(name) && (v != std::floor(v) || std::fabs(v) > 1e9))
          throw UsageError("--grid: " + name + ": " + key_number(v) + " is not an integer");
        if (!seen.insert(v).second) throw UsageError("--grid: " + name + ": value " + key_number(v) + " listed twice");
        axis.numbers.push_back(v);
        if (axis.numbers.size() > kMaxAxisValues)
          throw UsageError("--grid: " + name + ": more than " + std::to_string(kMaxAxisValues) + " values");
      }
    }
    axes.emplace(name, std::move(axis));
  }
  Grid g;
  double n = 1;
  for (const char* p : kGridParameters)
    if (auto it = axes.find(p); it != axes.end()) {
      n *= static_cast<double>(it->second.size());
      g.axes.push_back(std::move(it->second));
    }
  if (n > static_cast<double>(kMaxGridPoints))
    throw UsageError("--grid: " + key_number(n) + " points; at most " + std::to_string(kMaxGridPoints));
  return g;
}

SweepPoint grid_point(const Grid& grid, std::size_t i, const SyncParams& base_sync, const IdentifyParams& base) {
  SweepPoint p;
  p.sync = base_sync;
  p.sync.scope = SyncScope::Subject;
  p.params = base;
  for (std::size_t a = grid.axes.size(); a-- > 0;) {
    const GridAxis& ax = grid.axes[a];
    const std::size_t k = i % ax.size();
    i /= ax.size();
    const std::string& n = ax.name;
    const double v = ax.numbers.empty() ? 0.0 : ax.numbers[k];
    if (n == "mu") p.sync.mu = v;
    else if (n == "D") p.sync.D = static_cast<int>(v);
    else if (n == "b") p.sync.b = static_cast<int>(v);
    else if (n == "F") p.sync.F = static_cast<int>(v);
    else if (n == "alpha") p.params.alpha = v;
    else if (n == "d") p.params.d = static_cast<int>(v);
    else if (n == "boundary") p.sync.boundary = parse_boundary(ax.names[k]);
    else if (n == "covariance") p.params.covariance = parse_covariance(ax.names[k]);
    else if (n == "pca_scope") p.params.pca_scope = parse_pca_scope(ax.names[k]);
    else if (n == "holdout") p.params.holdout = parse_holdout(ax.names[k]);
  }
  return p;
}

std::string describe_point(const SweepPoint& p) {
  return "mu=" + key_number(p.sync.mu) + " D=" + std::to_string(p.sync.D) + " b=" + std::to_string(p.sync.b) +
         " F=" + std::to_string(p.sync.F) + " boundary=" + boundary_name(p.sync.boundary) +
         " alpha=" + key_number(p.params.alpha) + " d=" + std::to_string(p.params.d) +
         " covariance=" + covariance_name(p.params.covariance) + " pca_scope=" + pca_scope_name(p.params.pca_scope) +
         " holdout=" + holdout_name(p.params.holdout);
}

// --- stage counts ------------------------------------------------------------------------------

const char* sweep_stage_name(SweepStage s) {
  switch (s) {
    case SweepStage::Pca: return "pca";
    case SweepStage::Resample: return "resample";
    case SweepStage::Sync: return "sync";
    case SweepStage::Models: return "models";
    case SweepStage::Identify: return "identify";
  }
  return "?";
}

std::size_t StageCounts::total_computed() const {
  std::size_t n = 0;
  for (auto c : computed) n += c;
  return n;
}
std::size_t StageCounts::total_reused() const {
  std::size_t n = 0;
  for (auto c : reused) n += c;
  return n;
}

}  // namespace gaitflow
