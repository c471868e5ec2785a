#include "pipelines/sweep.hpp"

#include <oneapi/tbb/flow_graph.h>
#include <oneapi/tbb/global_control.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <set>
#include <tuple>
#include <unordered_map>

#include "engine/config.hpp"
#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "nodes/dsi.hpp"
#include "nodes/model.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/train.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace flow = oneapi::tbb::flow;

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
        if (!seen.insert(v).second)
          throw UsageError("--grid: " + name + ": value " + key_number(v) + " listed twice");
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

// --- keys --------------------------------------------------------------------------------------

namespace {

std::string exclude_text(const std::vector<int>& ex) {
  std::string s;
  for (int v : ex) s += (s.empty() ? "" : ",") + std::to_string(v);
  return s;
}

std::string sweep_description(const SweepOptions& opt) {
  const IdentifyParams& b = opt.base;
  std::string s = "protocol=" + std::string(protocol_name(b.protocol));
  if (b.protocol == Protocol::Subseq) s += " repeats=" + std::to_string(b.repeats);
  if (b.protocol == Protocol::KFold) s += " folds=" + std::to_string(b.folds);
  if (b.protocol == Protocol::Subseq || b.protocol == Protocol::KFold) s += " seed=" + std::to_string(b.seed);
  s += " exclude=" + exclude_text(b.exclude);
  s += " ends=" + std::string(ends_name(opt.model.ends));
  if (opt.model.ends == ModelEnds::Splice) s += std::to_string(opt.model.splice_window);
  // Defaults of the parameters not on the grid (they are part of every point).
  SweepPoint d;
  d.sync = opt.base_sync;
  d.params = b;
  s += " base=" + describe_point(d);
  return s + " grid=" + opt.grid.canonical();
}

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

std::string sweep_key(const SweepOptions& opt) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(fnv1a(sweep_description(opt))));
  return std::string(protocol_name(opt.base.protocol)) + "_" + buf;
}

// --- the run -----------------------------------------------------------------------------------

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

/// Store node -> compute node: a point whose inputs are loaded.
struct ComputeMsg {
  std::size_t grid = 0;
  std::shared_ptr<const IdentifyPlan> plan;
  std::shared_ptr<const IdentifyInputs> inputs;
  double load_seconds = 0;
};

/// -> store node: a point to start (from the limiter) or a finished one (from compute).
struct StoreMsg {
  bool done = false;
  std::size_t grid = 0;
  std::shared_ptr<IdentifyResult> result;  ///< done: null when the computation was interrupted
};

class SweepRun {
 public:
  explicit SweepRun(const SweepOptions& opt) : opt_(opt) {}

  SweepSummary run();
  /// Plans (validating every point) and estimates; no work, no writes.
  SweepEstimate estimate_only(int ranks) {
    plan();
    return estimate(ranks);
  }
  SweepRun(const SweepRun&) = delete;
  SweepRun& operator=(const SweepRun&) = delete;

 private:
  // --- planning (before any work) ---
  void plan();
  SweepEstimate estimate(int ranks);
  // --- the store node's work (serial) ---
  void on_store(const StoreMsg& m, flow::multifunction_node<StoreMsg, std::tuple<ComputeMsg, flow::continue_msg>>::output_ports_type& out);
  bool try_reuse(std::size_t g);
  void prepare_stages(std::size_t g);
  std::optional<std::vector<std::pair<std::string, SyncedSet>>> ensure_sync(const SyncParams& p, const std::string& key);
  void ensure_models(const IdentifyPlan& plan, const std::vector<std::pair<std::string, SyncedSet>>* fresh);
  const RowMatrix& ensure_resampled(int b, int F);
  const Pca& ensure_pca();
  const TrainingSet& training();
  const Store& reader();
  /// The store as this run sees it: the open writer (the store plus uncommitted stages) or the reader.
  const Store& view() { return writer_ ? static_cast<const Store&>(*writer_) : reader(); }
  StoreWriter& writer();
  void commit(bool with_table = false);
  void finish_point(std::size_t g, bool computed);
  void report_stage(const std::string& what);
  bool first_use(const std::string& key) { return counted_.insert(key).second; }
  bool cancelled() const { return opt_.cancel && opt_.cancel->load(); }

  const SweepOptions& opt_;
  Clock::time_point t0_ = Clock::now();
  // Per point only its row (parameters, F resolved, and identify key) and the index of its base
  // plan: points that differ only in alpha share one (a few hundred bytes per point in all).
  std::vector<std::shared_ptr<const IdentifyPlan>> bases_;
  std::vector<std::uint32_t> base_of_;    // grid order
  std::shared_ptr<const IdentifyPlan> plan_of(std::size_t g) const {
    auto p = std::make_shared<IdentifyPlan>(*bases_[base_of_[g]]);
    p->key = sum_.rows[g].identify_key;
    return p;
  }
  IdentifyOptions options_of(std::size_t g) const {
    IdentifyOptions io;
    io.store = opt_.store;
    io.sync = sum_.rows[g].point.sync;
    io.model = opt_.model;
    io.params = sum_.rows[g].point.params;
    io.threads = opt_.threads;
    return io;
  }
  std::vector<std::size_t> order_;        // plan order -> grid index
  std::vector<int> subject_;              // per cycle
  SweepSummary sum_;
  std::vector<char> have_;                // grid order: row finished
  std::size_t limit_ = 1;                 // points in flight, and the most pending results
  // Store-node state.
  std::set<std::string> counted_;         // stage keys counted in this run
  std::optional<Store> reader_;
  std::optional<StoreWriter> writer_;
  Clock::time_point writer_t0_;
  std::shared_ptr<const IdentifyInputs> last_inputs_;
  std::shared_ptr<const TrainingSet> training_;
  std::optional<Pca> pca_;
  bool pca_unwritten_ = false;
  std::string resampled_key_;
  RowMatrix resampled_;
  std::vector<std::shared_ptr<IdentifyResult>> pending_;  // finished, not yet committed
  std::vector<std::size_t> pending_grid_;
  double pending_seconds_ = 0, last_commit_seconds_ = 0;
  bool stopping_ = false;
  Clock::time_point last_stage_report_{};
};

void SweepRun::plan() {
  const Store in = Store::open_read(opt_.store);
  const auto subj = in.read_i32("/cycles/subject").data;
  subject_.assign(subj.begin(), subj.end());
  const std::size_t n = opt_.grid.points();
  sum_.rows.resize(n);
  base_of_.resize(n);
  std::map<std::string, std::uint32_t> memo;  // a point without its alpha -> its base plan
  std::unordered_map<std::uint64_t, std::size_t> key_of;  // hash of the identify key -> grid index
  for (std::size_t i = 0; i < n; ++i) {
    SweepPoint pt = grid_point(opt_.grid, i, opt_.base_sync, opt_.base);
    SweepPoint no_alpha = pt;
    no_alpha.params.alpha = 0;
    const std::string m = describe_point(no_alpha);
    try {
      auto it = memo.find(m);
      if (it == memo.end()) {
        IdentifyOptions io;
        io.store = opt_.store;
        io.sync = pt.sync;
        io.model = opt_.model;
        io.params = pt.params;
        io.threads = opt_.threads;
        bases_.push_back(std::make_shared<const IdentifyPlan>(plan_identify(in, io)));
        it = memo.emplace(m, static_cast<std::uint32_t>(bases_.size() - 1)).first;
      }
      base_of_[i] = it->second;
      pt.params.validate(bases_[it->second]->sync.F);
    } catch (const UsageError& e) {
      throw UsageError("grid point " + std::to_string(i) + " (" + describe_point(pt) + "): " + e.what());
    }
    const IdentifyPlan& base = *bases_[base_of_[i]];
    pt.sync = base.sync;
    SweepRow& row = sum_.rows[i];
    row.identify_key = identify_key(base.sync_key, pt.params);
    row.point = pt;
    if (auto [it, fresh] = key_of.emplace(fnv1a(row.identify_key), i);
        !fresh && sum_.rows[it->second].identify_key == row.identify_key)
      throw UsageError("--grid: points " + std::to_string(it->second) + " and " + std::to_string(i) +
                       " are the same computation (/identify/" + row.identify_key + "; F=0 means F=" +
                       std::to_string(pt.sync.F) + ")");
  }
  // Plan order: grouped by the syncs a point reads (first appearance), then by its models, so each
  // distinct synchronisation is computed once and the points that read it follow it.
  std::map<std::string, std::size_t> group, models;
  std::vector<std::tuple<std::size_t, std::size_t, std::size_t>> rank(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = *bases_[base_of_[i]];
    const std::string gk = p.uses_syncs ? p.sync_key + "|" + p.action_sync_key : "fold";
    const std::size_t gi = group.emplace(gk, group.size()).first->second;
    const std::size_t mi = models.emplace(p.model_key, models.size()).first->second;
    rank[i] = {gi, mi, i};
  }
  order_.resize(n);
  for (std::size_t i = 0; i < n; ++i) order_[i] = i;
  std::stable_sort(order_.begin(), order_.end(), [&](std::size_t a, std::size_t b) { return rank[a] < rank[b]; });
}

/// Seconds per cell (F x (2D + 1) x b) of the DSI kernels, and per cell (F x F) of the
/// subsequence scoring of one test against one model (two F x b x F products and, for alpha != 0,
/// a direction term per cell), timed here.
struct KernelCost {
  double dist = 0, path = 0, window = 0, window_direction = 0;
};

KernelCost time_kernels(int F, int D, int b, Boundary boundary) {
  // Cost grows with the cells; time them at a small size (a few milliseconds in all).
  const int Fc = std::min(F, 256), Dc = std::min({D, Fc - 1, 128});
  std::mt19937_64 rng(7);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<double> x(static_cast<std::size_t>(Fc) * static_cast<std::size_t>(b)), y(x.size());
  for (auto& v : x) v = nd(rng);
  for (auto& v : y) v = nd(rng);
  const DsiParams p{Dc, 0.05, boundary, Precision::Double};
  DsiWorkspace ws;
  std::vector<int> path;
  const double cells = static_cast<double>(Fc) * (2.0 * Dc + 1) * b;
  const auto per_cell = [&](const auto& fn) {
    fn();  // warm-up (the workspace grows once)
    int n = 0;
    const auto t0 = Clock::now();
    double elapsed = 0;
    do {
      fn();
      ++n;
      elapsed = since(t0);
    } while (elapsed < 2e-3 && n < 1000);
    return elapsed / n / cells;
  };
  KernelCost k;
  k.dist = per_cell([&] { (void)dsi_distance(x.data(), y.data(), Fc, b, p, ws); });
  k.path = per_cell([&] { (void)dsi_path(x.data(), y.data(), Fc, b, p, path, ws); });
  const Eigen::Map<const RowMatrix> X(x.data(), Fc, b), M(y.data(), Fc, b);
  RowMatrix P;
  double sink = 0;
  const double window_cells = static_cast<double>(Fc) * Fc;
  k.window = per_cell([&] {
    P = X * M.transpose() + X.cwiseAbs2() * M.transpose();
    sink += P(0, 0);
  }) * cells / window_cells;
  k.window_direction = per_cell([&] {
    for (Eigen::Index i = 0; i < P.size(); ++i) sink += direction_log_term(std::tanh(P.data()[i]));
  }) * cells / window_cells;
  if (sink == 42.4242) k.window += 1e-30;  // keeps the timed work from being optimised away
  return k;
}

SweepEstimate SweepRun::estimate(int ranks) {
  SweepEstimate e;
  e.points = sum_.rows.size();
  e.workers = effective_threads(opt_.threads) * std::max(1, ranks);
  const Store& st = reader();
  std::map<int, double> n_of;  // cycles per subject
  for (int s : subject_) n_of[s] += 1;
  const double N = static_cast<double>(subject_.size());
  double subject_pairs = 0;  // ordered pairs within subjects: a scope-subject synchronisation
  for (const auto& [s, n] : n_of) subject_pairs += n * (n - 1);
  // Serial work of the store node, measured on the paper set (12 MB, 2 cores): a new synchronisation
  // costs about 0.1 s of PCA, resampling and models plus its commit (a copy of the store, the
  // compressed writes: about 40 MB/s); a point about 0.05 s of loading and committing.
  std::error_code ec;
  const double store_bytes = static_cast<double>(fs::file_size(opt_.store, ec));
  const double sync_overhead = 0.1 + store_bytes / 4e7, point_overhead = 0.05;
  std::map<std::tuple<int, int, int, int>, KernelCost> kernels;
  const auto kernel = [&](const SyncParams& p) {
    const auto key = std::make_tuple(p.F, p.D, p.b, static_cast<int>(p.boundary));
    if (auto it = kernels.find(key); it != kernels.end()) return it->second;
    if (kernels.size() < 16) return kernels.emplace(key, time_kernels(p.F, p.D, p.b, p.boundary)).first->second;
    KernelCost mean;
    for (const auto& [k, c] : kernels) {
      mean.dist += c.dist / static_cast<double>(kernels.size());
      mean.path += c.path / static_cast<double>(kernels.size());
    }
    return mean;
  };
  std::set<std::string> syncs;
  double seconds = 0, serial = 0;  // parallel kernel work; serial store-node work
  for (std::size_t i = 0; i < sum_.rows.size(); ++i) {
    const SweepRow& row = sum_.rows[i];
    if (st.exists("/identify/" + row.identify_key + "/accuracy")) continue;
    ++e.to_compute;
    const IdentifyPlan& p = *bases_[base_of_[i]];
    const IdentifyParams& ip = row.point.params;
    const SyncParams& sp = p.sync;
    const KernelCost k = kernel(sp);
    const double F = sp.F, cells = F * (2.0 * sp.D + 1) * sp.b;
    const double dist = k.dist * cells, path = k.path * cells;
    const double window = F * F * (k.window + (row.point.params.alpha != 0 ? k.window_direction : 0));
    if (p.uses_syncs) {
      if (syncs.insert(p.sync_key).second && !st.exists("/sync/" + p.sync_key)) {
        ++e.syncs;
        seconds += subject_pairs * dist + N * path;
        serial += sync_overhead;
      }
      if (!p.action_sync_key.empty() && syncs.insert(p.action_sync_key).second &&
          !st.exists("/sync/" + p.action_sync_key)) {
        ++e.syncs;
        seconds += N * (N - 1) * dist + N * path;
        serial += sync_overhead;
      }
    }
    double Nel = 0, sq = 0;  // eligible cycles; sum of n (n - 1) over the eligible subjects
    for (int s : p.eligible) {
      Nel += n_of[s];
      sq += n_of[s] * (n_of[s] - 1);
    }
    const double S = static_cast<double>(p.eligible.size());
    const bool action = ip.covariance != Covariance::Pca;
    const double relearn_action = action ? (N - 1) * path : 0;  // per unit
    double units = 0, cost = 0;
    switch (ip.protocol) {
      case Protocol::FullCycle:
        units = Nel;
        cost = Nel * S * path + sq * path;
        break;
      case Protocol::KFold:
        units = std::min(static_cast<double>(ip.folds), Nel);
        cost = Nel * S * path + units * std::min(Nel, (Nel / units) * (Nel / std::max(S, 1.0))) * path;
        break;
      case Protocol::Subseq:
        units = ip.repeats;
        cost = units * (S * S * window + Nel * path);
        break;
      case Protocol::SubseqAll:
        units = Nel;
        cost = Nel * S * window + sq * path;
        break;
    }
    cost += units * relearn_action;
    if (ip.pca_scope == PcaScope::Fold)  // each unit: its own distances and full models
      cost += units * (sq * dist + Nel * path + (action ? N * (N - 1) * dist + N * path : 0));
    seconds += cost;
    serial += point_overhead;
  }
  e.seconds = serial + seconds / e.workers;
  return e;
}

const Store& SweepRun::reader() {
  if (!reader_) reader_.emplace(Store::open_read(opt_.store));
  return *reader_;
}

StoreWriter& SweepRun::writer() {
  if (!writer_) {
    reader_.reset();  // never two handles on the store while it is being replaced
    writer_t0_ = Clock::now();
    writer_.emplace(opt_.store, producer_string());
  }
  return *writer_;
}

const TrainingSet& SweepRun::training() {
  if (!training_) training_ = std::make_shared<const TrainingSet>(read_training_set(view()));
  return *training_;
}

const Pca& SweepRun::ensure_pca() {
  if (pca_) return *pca_;
  const bool first = first_use("pca");
  const Store& st = view();
  if (st.exists("/pca/mean") && st.exists("/pca/components") && st.exists("/pca/eigenvalues") &&
      st.exists("/pca/explained_variance_ratio")) {
    Pca p;
    const auto mean = st.read_f64("/pca/mean").data;
    const auto ev = st.read_f64("/pca/eigenvalues").data;
    const auto ratio = st.read_f64("/pca/explained_variance_ratio").data;
    p.mean = Eigen::Map<const Eigen::VectorXd>(mean.data(), static_cast<Eigen::Index>(mean.size()));
    p.components = st.read_matrix("/pca/components");
    p.eigenvalues = Eigen::Map<const Eigen::VectorXd>(ev.data(), static_cast<Eigen::Index>(ev.size()));
    p.explained_variance_ratio = Eigen::Map<const Eigen::VectorXd>(ratio.data(), static_cast<Eigen::Index>(ratio.size()));
    pca_ = std::move(p);
    if (first) sum_.counts.reused[static_cast<std::size_t>(SweepStage::Pca)]++;
  } else {
    report_stage("pca");
    pca_ = fit_training_pca(training());
    pca_unwritten_ = true;
    if (first) sum_.counts.computed[static_cast<std::size_t>(SweepStage::Pca)]++;
  }
  return *pca_;
}

const RowMatrix& SweepRun::ensure_resampled(int b, int F) {
  const std::string key = "b" + std::to_string(b) + "_F" + std::to_string(F);
  if (resampled_key_ == key) return resampled_;
  const bool first = first_use("resample:" + key);
  // A stored sync of the same b and F holds exactly this resampling (same Ω, same spline).
  const Store& st = view();
  const auto N = static_cast<Eigen::Index>(subject_.size());
  RowMatrix R(N, static_cast<Eigen::Index>(F) * b);
  std::vector<char> filled(static_cast<std::size_t>(N), 0);
  bool found = false;
  if (st.exists("/sync") && st.exists("/pca/mean"))
    for (const auto& k : st.list("/sync")) {
      const std::string g = "/sync/" + k;
      if (!st.has_attr(g, "b") || st.read_attr_i64(g, "b") != b || st.read_attr_i64(g, "F") != F) continue;
      std::vector<std::string> sets;
      if (st.exists(g + "/resampled")) sets.push_back(g);
      else
        for (const auto& s : st.list(g)) sets.push_back(g + "/" + s);
      for (const auto& s : sets) {
        const auto rows = st.read_i64(s + "/cycles").data;
        const auto res = st.read_f64(s + "/resampled").data;
        if (res.size() != rows.size() * static_cast<std::size_t>(R.cols())) continue;
        for (std::size_t r = 0; r < rows.size(); ++r) {
          if (rows[r] < 0 || rows[r] >= N) continue;
          std::copy(res.begin() + static_cast<std::ptrdiff_t>(r * static_cast<std::size_t>(R.cols())),
                    res.begin() + static_cast<std::ptrdiff_t>((r + 1) * static_cast<std::size_t>(R.cols())),
                    R.row(rows[r]).data());
          filled[static_cast<std::size_t>(rows[r])] = 1;
        }
      }
      found = std::all_of(filled.begin(), filled.end(), [](char c) { return c != 0; });
      if (found) break;
    }
  if (found) {
    if (first) sum_.counts.reused[static_cast<std::size_t>(SweepStage::Resample)]++;
  } else {
    const Pca& pca = ensure_pca();
    report_stage("resample " + key);
    R = resample_set(training(), pca, b, F, opt_.threads);
    if (first) sum_.counts.computed[static_cast<std::size_t>(SweepStage::Resample)]++;
  }
  resampled_ = std::move(R);
  resampled_key_ = key;
  return resampled_;
}

std::optional<std::vector<std::pair<std::string, SyncedSet>>> SweepRun::ensure_sync(const SyncParams& p,
                                                                                   const std::string& key) {
  if (!first_use("sync:" + key)) return std::nullopt;  // handled earlier in this run: stored now
  if (view().exists("/sync/" + key) && view().exists("/pca/explained_variance_ratio")) {
    sum_.counts.reused[static_cast<std::size_t>(SweepStage::Sync)]++;
    return std::nullopt;
  }
  const RowMatrix& R = ensure_resampled(p.b, p.F);
  const DsiParams dsi = p.dsi();
  std::vector<std::pair<std::string, SyncedSet>> synced;
  const auto sets = sync_sets(subject_, p.scope);
  std::size_t done_before = 0, total = 0;
  for (const auto& [name, rows] : sets) total += rows.size() * (rows.size() - 1);
  for (const auto& [name, rows] : sets) {
    RowMatrix x(static_cast<Eigen::Index>(rows.size()), R.cols());
    for (std::size_t k = 0; k < rows.size(); ++k) x.row(static_cast<Eigen::Index>(k)) = R.row(rows[k]);
    const AllPairsProgress progress = [&](std::size_t done, std::size_t) {
      if (cancelled()) throw Interrupted();  // a task boundary inside the all-pairs pass
      char pct[32];
      std::snprintf(pct, sizeof pct, " %.0f%%", total ? 100.0 * static_cast<double>(done_before + done) / static_cast<double>(total) : 100.0);
      report_stage("sync " + key + pct);
    };
    if (cancelled()) throw Interrupted();
    synced.emplace_back(name, synchronize_set(x, rows, p.F, p.b, dsi, opt_.threads, progress));
    done_before += rows.size() * (rows.size() - 1);
  }
  StoreWriter& w = writer();
  if (pca_unwritten_) {
    write_pca(w, *pca_);
    pca_unwritten_ = false;
  }
  write_sync_group(w, key, p, synced);
  sum_.counts.computed[static_cast<std::size_t>(SweepStage::Sync)]++;
  return synced;
}

void SweepRun::ensure_models(const IdentifyPlan& plan, const std::vector<std::pair<std::string, SyncedSet>>* fresh) {
  const std::string& mk = plan.model_key;
  if (!first_use("models:" + mk)) return;
  if (view().exists("/models/" + mk)) {
    sum_.counts.reused[static_cast<std::size_t>(SweepStage::Models)]++;
    return;
  }
  const int F = plan.sync.F, b = plan.sync.b;
  std::vector<std::pair<std::string, std::pair<ActionModel, std::vector<std::int64_t>>>> learnt;
  if (fresh) {
    for (const auto& [name, s] : *fresh) learnt.push_back({name, {learn_model(s.synchronized, F, b, plan.model), s.cycles}});
  } else {
    const Store& st = view();
    const std::string sg = "/sync/" + plan.sync_key;
    for (const auto& name : st.list(sg)) {
      const auto syn = st.read_f64(sg + "/" + name + "/synchronized");
      const auto N = static_cast<Eigen::Index>(syn.shape[0]);
      const RowMatrix X = Eigen::Map<const RowMatrix>(syn.data.data(), N, static_cast<Eigen::Index>(F) * b);
      learnt.push_back({name, {learn_model(X, F, b, plan.model), st.read_i64(sg + "/" + name + "/cycles").data}});
    }
  }
  StoreWriter& w = writer();
  const std::string root = "/models/" + mk;
  for (const auto& [name, m] : learnt) write_model(w, root + "/" + name, m.first, m.second, plan.sync_key);
  w.set_attr(root, "sync", plan.sync_key);
  w.set_attr(root, "d", static_cast<std::int64_t>(plan.model.d));
  w.set_attr(root, "ends", ends_name(plan.model.ends));
  sum_.counts.computed[static_cast<std::size_t>(SweepStage::Models)]++;
}

bool SweepRun::try_reuse(std::size_t g) {
  const std::string grp = "/identify/" + sum_.rows[g].identify_key;  // (keys are unique: see plan())
  const Store& st = reader();
  if (!st.exists(grp + "/accuracy")) return false;
  SweepRow& row = sum_.rows[g];
  row.accuracy = st.read_scalar_double(grp + "/accuracy");
  row.mean_class_accuracy = st.read_scalar_double(grp + "/mean_class_accuracy");
  row.seconds = st.has_attr(grp, "seconds") ? st.read_attr_double(grp, "seconds") : 0.0;
  row.tests = st.exists(grp + "/true") ? static_cast<std::size_t>(st.shape(grp + "/true")[0]) : 0;
  row.computed = false;
  sum_.counts.reused[static_cast<std::size_t>(SweepStage::Identify)]++;
  return true;
}

void SweepRun::prepare_stages(std::size_t g) {
  const IdentifyPlan& p = *bases_[base_of_[g]];
  if (!p.uses_syncs) return;
  const auto fresh = ensure_sync(p.sync, p.sync_key);
  if (!p.action_sync_key.empty()) {
    SyncParams all = p.sync;
    all.scope = SyncScope::All;
    ensure_sync(all, p.action_sync_key);
  }
  ensure_models(p, fresh ? &*fresh : nullptr);
  if (writer_) commit();  // the new stages (with any pending results) before the point reads them
}

void SweepRun::commit(bool with_table) {
  StoreWriter& w = writer();
  for (const auto& r : pending_) write_identify_group(w, *r);
  if (with_table) {
    const std::string g = "/sweeps/" + sum_.key;
    if (w.exists(g)) w.remove(g);
    w.create_group(g);
    const std::size_t n = sum_.rows.size();
    std::vector<double> mu(n), alpha(n), acc(n), mca(n), secs(n);
    std::vector<std::int64_t> D(n), b(n), F(n), d(n), tests(n);
    std::vector<std::string> boundary(n), cov(n), scope(n), holdout(n), key(n);
    std::size_t best = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const SweepRow& r = sum_.rows[i];
      mu[i] = r.point.sync.mu;
      D[i] = r.point.sync.D;
      b[i] = r.point.sync.b;
      F[i] = r.point.sync.F;
      boundary[i] = boundary_name(r.point.sync.boundary);
      alpha[i] = r.point.params.alpha;
      d[i] = r.point.params.d;
      cov[i] = covariance_name(r.point.params.covariance);
      scope[i] = pca_scope_name(r.point.params.pca_scope);
      holdout[i] = holdout_name(r.point.params.holdout);
      acc[i] = r.accuracy;
      mca[i] = r.mean_class_accuracy;
      secs[i] = r.seconds;
      tests[i] = static_cast<std::int64_t>(r.tests);
      key[i] = r.identify_key;
      const SweepRow& bb = sum_.rows[best];
      if (r.accuracy > bb.accuracy || (r.accuracy == bb.accuracy && r.mean_class_accuracy > bb.mean_class_accuracy))
        best = i;
    }
    w.write(g + "/mu", mu);
    w.write(g + "/D", D);
    w.write(g + "/b", b);
    w.write(g + "/F", F);
    w.write(g + "/boundary", boundary);
    w.write(g + "/alpha", alpha);
    w.write(g + "/d", d);
    w.write(g + "/covariance", cov);
    w.write(g + "/pca_scope", scope);
    w.write(g + "/holdout", holdout);
    w.write(g + "/accuracy", acc);
    w.write(g + "/mean_class_accuracy", mca);
    w.write(g + "/seconds", secs);
    w.write(g + "/tests", tests);
    w.write(g + "/identify_key", key);
    const IdentifyParams& bp = opt_.base;
    w.set_attr(g, "grid", opt_.grid.canonical());
    w.set_attr(g, "description", sweep_description(opt_));
    w.set_attr(g, "protocol", protocol_name(bp.protocol));
    if (bp.protocol == Protocol::Subseq) w.set_attr(g, "repeats", static_cast<std::int64_t>(bp.repeats));
    if (bp.protocol == Protocol::KFold) w.set_attr(g, "folds", static_cast<std::int64_t>(bp.folds));
    w.set_attr(g, "seed", static_cast<std::int64_t>(bp.seed));
    w.set_attr(g, "excluded_subjects", exclude_text(bp.exclude));
    w.set_attr(g, "ends", ends_name(opt_.model.ends));
    w.set_attr(g, "points", static_cast<std::int64_t>(n));
    w.set_attr(g, "columns",
               "mu,D,b,F,boundary,alpha,d,covariance,pca_scope,holdout,accuracy,mean_class_accuracy,seconds,tests,"
               "identify_key");
    w.set_attr(g, "best_point", static_cast<std::int64_t>(best));
    std::string stages;
    for (std::size_t s = 0; s < kSweepStages; ++s)
      stages += (s ? " " : "") + std::string(sweep_stage_name(static_cast<SweepStage>(s))) + "=" +
                std::to_string(sum_.counts.computed[s]) + "/" + std::to_string(sum_.counts.reused[s]);
    w.set_attr(g, "last_run_stages_computed_reused", stages);
    w.set_attr(g, "last_run_stages_computed", static_cast<std::int64_t>(sum_.counts.total_computed()));
    w.set_attr(g, "last_run_stages_reused", static_cast<std::int64_t>(sum_.counts.total_reused()));
    w.set_attr(g, "last_run_seconds", since(t0_));
  }
  w.commit();
  writer_.reset();
  last_commit_seconds_ = since(writer_t0_);
  std::vector<std::size_t> committed;
  committed.swap(pending_grid_);
  pending_.clear();
  pending_seconds_ = 0;
  for (std::size_t g : committed) finish_point(g, true);
}

void SweepRun::finish_point(std::size_t g, bool computed) {
  have_[g] = 1;
  sum_.rows[g].computed = computed;
  sum_.finished++;
  if (!opt_.progress) return;
  SweepProgress ev;
  ev.kind = SweepProgress::Kind::Point;
  ev.done = sum_.finished;
  ev.total = sum_.rows.size();
  ev.row = &sum_.rows[g];
  ev.index = g;
  ev.counts = sum_.counts;
  ev.elapsed = since(t0_);
  ev.eta = ev.done ? ev.elapsed / static_cast<double>(ev.done) * static_cast<double>(ev.total - ev.done) : -1;
  opt_.progress(ev);
}

void SweepRun::report_stage(const std::string& what) {
  if (!opt_.progress) return;
  const auto now = Clock::now();
  if (now - last_stage_report_ < std::chrono::milliseconds(200)) return;
  last_stage_report_ = now;
  SweepProgress ev;
  ev.kind = SweepProgress::Kind::Stage;
  ev.done = sum_.finished;
  ev.total = sum_.rows.size();
  ev.stage = what;
  ev.counts = sum_.counts;
  ev.elapsed = since(t0_);
  opt_.progress(ev);
}

void SweepRun::on_store(const StoreMsg& m,
                        flow::multifunction_node<StoreMsg, std::tuple<ComputeMsg, flow::continue_msg>>::output_ports_type& out) {
  const std::size_t g = m.grid;
  if (m.done) {
    if (m.result) {
      sum_.rows[g].accuracy = m.result->accuracy;
      sum_.rows[g].mean_class_accuracy = m.result->mean_class_accuracy;
      sum_.rows[g].seconds = m.result->seconds;
      sum_.rows[g].tests = m.result->tests.size();
      sum_.counts.computed[static_cast<std::size_t>(SweepStage::Identify)]++;
      pending_seconds_ += m.result->seconds;
      pending_.push_back(m.result);
      pending_grid_.push_back(g);
      if (pending_.size() >= limit_ || pending_seconds_ >= 4 * last_commit_seconds_) commit();
    } else {
      stopping_ = true;
    }
    std::get<1>(out).try_put(flow::continue_msg{});
    return;
  }
  if (stopping_ || cancelled()) {
    stopping_ = true;
    std::get<1>(out).try_put(flow::continue_msg{});
    return;
  }
  try {
    if (try_reuse(g)) {
      finish_point(g, false);
      std::get<1>(out).try_put(flow::continue_msg{});
      return;
    }
    prepare_stages(g);
    const auto t = Clock::now();
    auto plan = plan_of(g);
    last_inputs_ = load_identify_inputs(reader(), *plan, last_inputs_);
    std::get<0>(out).try_put(ComputeMsg{g, std::move(plan), last_inputs_, since(t)});
  } catch (const Interrupted&) {
    // Only finished stages are in the writer (a stage writes once computed): keep them.
    stopping_ = true;
    if (writer_) commit();
    std::get<1>(out).try_put(flow::continue_msg{});
  }
}

SweepSummary SweepRun::run() {
  sum_.key = sweep_key(opt_);
  plan();  // everything validated before any work
  if (opt_.check_size) {
    const SweepEstimate e = estimate(1);
    progress::note(describe_estimate(e));
    check_sweep_size(e, opt_.yes);
  }
  const std::size_t n = sum_.rows.size();
  if (opt_.share_count > 1) {
    // A distributed run's share: a contiguous slice of the plan order, so that the points
    // reading one synchronisation mostly land on one rank (only a slice's edges repeat a sync).
    const auto K = static_cast<std::size_t>(opt_.share_count), r = static_cast<std::size_t>(opt_.share_index);
    std::vector<std::size_t> mine(order_.begin() + static_cast<std::ptrdiff_t>(r * n / K),
                                  order_.begin() + static_cast<std::ptrdiff_t>((r + 1) * n / K));
    order_.swap(mine);
  }
  have_.assign(n, 0);
  const int threads = effective_threads(opt_.threads);
  const std::size_t L = opt_.max_in_flight ? opt_.max_in_flight : std::max<std::size_t>(2, static_cast<std::size_t>(threads) / 4);
  limit_ = L;
  oneapi::tbb::global_control limit_threads(oneapi::tbb::global_control::max_allowed_parallelism,
                                            static_cast<std::size_t>(threads));
  std::exception_ptr failure;
  try {
    run_in_arena(threads, [&] {
      flow::graph graph;
      std::size_t next = 0;
      flow::input_node<StoreMsg> source(graph, [&](oneapi::tbb::flow_control& fc) -> StoreMsg {
        if (next >= order_.size() || cancelled()) {
          fc.stop();
          return {};
        }
        return StoreMsg{false, order_[next++], nullptr};
      });
      flow::limiter_node<StoreMsg> limiter(graph, L);
      using StoreNode = flow::multifunction_node<StoreMsg, std::tuple<ComputeMsg, flow::continue_msg>>;
      StoreNode store(graph, flow::serial, [&](const StoreMsg& m, StoreNode::output_ports_type& out) { on_store(m, out); });
      flow::function_node<ComputeMsg, StoreMsg> compute(graph, flow::unlimited, [&](const ComputeMsg& c) {
        StoreMsg m{true, c.grid, nullptr};
        try {
          auto r = std::make_shared<IdentifyResult>(compute_identify(*c.inputs, *c.plan, options_of(c.grid), opt_.cancel));
          r->seconds += c.load_seconds;
          m.result = std::move(r);
        } catch (const Interrupted&) {
        }
        return m;
      });
      flow::make_edge(source, limiter);
      flow::make_edge(limiter, store);
      flow::make_edge(flow::output_port<0>(store), compute);
      flow::make_edge(compute, store);
      flow::make_edge(flow::output_port<1>(store), limiter.decrementer());
      source.activate();
      graph.wait_for_all();
    });
  } catch (...) {
    failure = std::current_exception();
  }
  writer_.reset();
  sum_.interrupted = stopping_ || cancelled();
  const auto finished = static_cast<std::size_t>(std::count(have_.begin(), have_.end(), 1));
  const bool complete = !failure && !sum_.interrupted && finished + pending_grid_.size() == n;
  // Whatever finished is committed (also after an error or an interrupt); the table only when
  // every point has its result.
  try {
    if (complete || !pending_.empty()) commit(complete);
  } catch (...) {
    if (!failure) throw;
  }
  if (failure) std::rethrow_exception(failure);
  sum_.seconds = since(t0_);
  return sum_;
}

}  // namespace

SweepEstimate estimate_sweep(const SweepOptions& opt, int ranks) {
  SweepOptions copy = opt;
  SweepRun run(copy);
  return run.estimate_only(ranks);
}

namespace {

/// "12.3 s" under a minute, else "m:ss" / "h:mm:ss".
std::string duration_text(double seconds) {
  if (seconds >= 60) return progress::clock_text(seconds);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f s", seconds);
  return buf;
}

}  // namespace

std::string describe_estimate(const SweepEstimate& e) {
  return "sweep: " + std::to_string(e.points) + " points: " + std::to_string(e.to_compute) + " to compute (" +
         std::to_string(e.points - e.to_compute) + " stored), " + std::to_string(e.syncs) +
         " synchronisations; estimated " + duration_text(e.seconds) + " with " + std::to_string(e.workers) +
         " threads";
}

void check_sweep_size(const SweepEstimate& e, bool yes) {
  if (yes || (e.to_compute <= kConfirmPoints && e.seconds <= kConfirmSeconds)) return;
  throw UsageError("sweep: " + std::to_string(e.to_compute) + " points to compute (of " + std::to_string(e.points) +
                   "), estimated " + duration_text(e.seconds) + " with " + std::to_string(e.workers) +
                   " threads; a sweep of more than " + std::to_string(kConfirmPoints) +
                   " points or an estimated hour needs --yes (pass --yes to run it, or use a smaller --grid)");
}

SweepSummary run_sweep(const SweepOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  SweepOptions copy = opt;
  SweepRun run(copy);
  return run.run();
}

SweepSummary run_sweep_distributed(const SweepOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const int K = dist::size(), r = dist::rank();
  if (K == 1) return run_sweep(opt);
  const auto t0 = Clock::now();
  if (opt.check_size) {  // once for the whole grid, on every rank (a rank that refuses ends them all)
    const SweepEstimate e = estimate_sweep(opt, K);
    if (r == 0) progress::note(describe_estimate(e));
    check_sweep_size(e, opt.yes);
  }
  // 1. This rank's points, on its own shard (a copy of the store: the stages it already holds
  //    are reused, the new ones stay in the shard).
  // Not <store>.tmp.<pid> itself: that is the temp file of rank 0's own writer of the store.
  const std::string shard = opt.store + ".tmp." + std::to_string(::getpid()) + ".shard";
  dist::remove_on_abort(shard);
  dist::remove_on_abort(shard + ".lock");
  fs::copy_file(opt.store, shard, fs::copy_options::overwrite_existing);
  SweepOptions so = opt;
  so.check_size = false;
  so.store = shard;
  so.share_index = r;
  so.share_count = K;
  if (r != 0) so.progress = nullptr;
  const std::size_t n = opt.grid.points();
  dist::set_work("sweep points " + std::to_string(static_cast<std::size_t>(r) * n / static_cast<std::size_t>(K)) +
                 ".." + std::to_string((static_cast<std::size_t>(r) + 1) * n / static_cast<std::size_t>(K)) +
                 " of the plan order of " + std::to_string(n) + ", shard " + shard);
  const SweepSummary mine = run_sweep(so);
  dist::fault_point("sweep");
  dist::set_work("");
  // 2. Gather the shards' names (pids), statuses and stage counts on rank 0.
  std::vector<double> info{static_cast<double>(::getpid()), mine.interrupted ? 1.0 : 0.0};
  for (std::size_t k = 0; k < kSweepStages; ++k) {
    info.push_back(static_cast<double>(mine.counts.computed[k]));
    info.push_back(static_cast<double>(mine.counts.reused[k]));
  }
  const std::vector<double> all = dist::gather_to_root(info);
  SweepSummary sum;
  if (r == 0) {
    bool interrupted = false;
    StageCounts counts;
    StoreWriter w(opt.store, producer_string());
    for (int q = 0; q < K; ++q) {
      const double* v = all.data() + static_cast<std::size_t>(q) * info.size();
      interrupted = interrupted || v[1] != 0.0;
      for (std::size_t k = 0; k < kSweepStages; ++k) {
        counts.computed[k] += static_cast<std::size_t>(v[2 + 2 * k]);
        counts.reused[k] += static_cast<std::size_t>(v[3 + 2 * k]);
      }
      const std::string path = opt.store + ".tmp." + std::to_string(static_cast<long>(v[0])) + ".shard";
      const Store s = Store::open_read(path);
      if (s.exists("/pca") && !w.exists("/pca")) w.copy_from(s, "/pca");
      for (const char* top : {"/sync", "/models", "/identify"}) {
        if (!s.exists(top)) continue;
        for (const auto& name : s.list(top)) {
          const std::string g = std::string(top) + "/" + name;
          if (!w.exists(g)) w.copy_from(s, g);
        }
      }
    }
    w.commit();
    // 3. The whole grid on the store: every stage is there now, so this only writes the table.
    if (interrupted) {
      sum = mine;
      sum.interrupted = true;
    } else {
      SweepOptions whole = opt;
      whole.check_size = false;
      sum = run_sweep(whole);
    }
    sum.counts = counts;
    sum.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  } else {
    sum = mine;
  }
  dist::barrier();  // rank 0 has read every shard
  std::error_code ec;
  fs::remove(shard, ec);
  fs::remove(shard + ".lock", ec);
  dist::remove_on_abort("");
  return sum;
}

// --- stored sweeps -----------------------------------------------------------------------------

std::vector<SweepTable> read_sweep_tables(const Store& st) {
  std::vector<SweepTable> out;
  if (!st.exists("/sweeps")) return out;
  for (const auto& key : st.list("/sweeps")) {
    const std::string g = "/sweeps/" + key;
    if (!st.exists(g + "/accuracy")) continue;
    SweepTable t;
    t.key = key;
    t.protocol = st.has_attr(g, "protocol") ? st.read_attr_string(g, "protocol") : "?";
    t.grid = st.has_attr(g, "grid") ? st.read_attr_string(g, "grid") : "";
    std::vector<std::string> cols;
    if (st.has_attr(g, "columns")) cols = split(st.read_attr_string(g, "columns"), ',');
    else cols = st.list(g);
    const std::size_t n = static_cast<std::size_t>(st.shape(g + "/accuracy")[0]);
    t.cells.assign(n, {});
    for (const auto& c : cols) {
      const std::string ds = g + "/" + c;
      if (!st.is_dataset(ds) || st.shape(ds).size() != 1 || st.shape(ds)[0] != n) continue;
      t.columns.push_back(c);
      std::vector<std::string> text(n);
      try {
        const auto v = st.read_f64(ds).data;
        for (std::size_t i = 0; i < n; ++i) text[i] = key_number(v[i]);
      } catch (const StoreError&) {
        try {
          const auto v = st.read_i64(ds).data;
          for (std::size_t i = 0; i < n; ++i) text[i] = std::to_string(v[i]);
        } catch (const StoreError&) {
          text = st.read_strings(ds);
        }
      }
      for (std::size_t i = 0; i < n; ++i) t.cells[i].push_back(text[i]);
    }
    t.accuracy = st.read_f64(g + "/accuracy").data;
    t.mean_class_accuracy = st.exists(g + "/mean_class_accuracy") ? st.read_f64(g + "/mean_class_accuracy").data
                                                                   : std::vector<double>(n, 0.0);
    out.push_back(std::move(t));
  }
  return out;
}

std::ptrdiff_t best_row(const SweepTable& t) {
  std::ptrdiff_t best = -1;
  for (std::size_t i = 0; i < t.accuracy.size(); ++i) {
    if (best < 0) {
      best = static_cast<std::ptrdiff_t>(i);
      continue;
    }
    const auto b = static_cast<std::size_t>(best);
    if (t.accuracy[i] > t.accuracy[b] ||
        (t.accuracy[i] == t.accuracy[b] && t.mean_class_accuracy[i] > t.mean_class_accuracy[b]))
      best = static_cast<std::ptrdiff_t>(i);
  }
  return best;
}

std::vector<std::string> export_sweep_csv(const std::string& store, const std::string& dir) {
  const Store st = Store::open_read(store);
  const auto tables = read_sweep_tables(st);
  if (tables.empty()) throw DataError(store + ": no stored sweeps (/sweeps)");
  fs::create_directories(dir);
  std::vector<std::string> files;
  for (const auto& t : tables) {
    const fs::path file = fs::path(dir) / ("sweep_" + t.key + ".csv");
    std::ofstream f(file);
    if (!f) throw DataError("cannot write " + file.string());
    for (std::size_t c = 0; c < t.columns.size(); ++c) f << (c ? "," : "") << t.columns[c];
    f << "\n";
    for (const auto& row : t.cells) {
      for (std::size_t c = 0; c < row.size(); ++c) f << (c ? "," : "") << row[c];
      f << "\n";
    }
    if (!f) throw DataError("cannot write " + file.string());
    files.push_back(file.string());
  }
  return files;
}

std::vector<std::string> remove_stale_temp_files(const std::string& store) {
  std::vector<std::string> removed;
  const fs::path target(store);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = target.filename().string() + ".tmp.";
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind(prefix, 0) != 0) continue;
    // <store>.tmp.<pid>, or a distributed sweep's shard <store>.tmp.<pid>.shard and what it
    // leaves beside itself: <store>.tmp.<pid>.shard.lock, <store>.tmp.<pid>.shard.tmp.<pid2>
    const std::string rest = name.substr(prefix.size());
    const std::string pid = rest.substr(0, rest.find_first_not_of("0123456789"));
    std::string tail = rest.substr(pid.size());
    if (tail.rfind(".shard", 0) == 0) tail = tail.substr(6);
    // A writer's temp file is <store>.tmp.<pid>.<8 of [0-9a-z]> (before: <store>.tmp.<pid>).
    const auto temp_tail = [](const std::string& t) {  // "" or ".<tag>"
      return t.empty() || (t.size() == 9 && t[0] == '.' &&
                           t.find_first_not_of("0123456789abcdefghijklmnopqrstuvwxyz", 1) == std::string::npos);
    };
    const bool temp = temp_tail(tail);
    bool companion = tail == ".lock";
    if (tail.rfind(".tmp.", 0) == 0) {  // the shard's own writer's temp file: .tmp.<pid2>[.<tag>]
      const std::size_t end = tail.find_first_not_of("0123456789", 5);
      companion = end != 5 && temp_tail(end == std::string::npos ? "" : tail.substr(end));
    }
    if (pid.empty() || pid.size() > 9 || !(temp || companion)) continue;
    const long p = std::strtol(pid.c_str(), nullptr, 10);
    if (p <= 0 || p == static_cast<long>(::getpid())) continue;
    if (::kill(static_cast<pid_t>(p), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
    std::error_code rm;
    if (fs::remove(e.path(), rm)) removed.push_back(e.path().string());
  }
  return removed;
}

}  // namespace gaitflow
