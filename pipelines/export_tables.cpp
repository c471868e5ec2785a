// `gaitflow export --csv`: the store as tidy tables, one CSV per table (docs/outputs.md), cycles
// named by trial and index within the trial, subjects by name, columns by what they hold.
#include <algorithm>
#include <filesystem>
#include <map>
#include <optional>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/body_model.hpp"
#include "nodes/postures.hpp"
#include "pipelines/detail/csv.hpp"
#include "pipelines/export.hpp"
#include "pipelines/identify_protocols.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sweep.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace {

using Strings = std::vector<std::string>;

Strings with(Strings head, const Strings& tail) {
  head.insert(head.end(), tail.begin(), tail.end());
  return head;
}

Strings pc_columns(std::size_t b, const std::string& prefix = "") {
  Strings c;
  for (std::size_t k = 1; k <= b; ++k) c.push_back(prefix + "pc" + std::to_string(k));
  return c;
}

/// The Tidy export of one store: the cycle labels once, the tables appended to `files`.
struct Exporter {
  const Store& st;
  fs::path dir;
  Strings& files;
  CycleLabels labels;
  std::vector<int> k;  // index of each row of /cycles within its trial

  Exporter(const Store& s, fs::path d, Strings& f) : st(s), dir(std::move(d)), files(f) {
    labels = read_cycle_labels(st);
    k = cycles_in_trial(labels);
  }

  csv::Table table(const std::string& name, const Strings& columns) {
    return csv::Table(dir / (name + ".csv"), columns);
  }
  void done(csv::Table& t) { files.push_back(t.close()); }

  std::size_t checked(std::int64_t row) const {
    if (row < 0 || static_cast<std::size_t>(row) >= labels.trial.size())
      throw StoreError(st.path() + ": row " + std::to_string(row) + " is not a row of /cycles (damaged store?)");
    return static_cast<std::size_t>(row);
  }
  /// trial, cycle (index within the trial), subject of row `row` of /cycles.
  void cycle_cells(csv::Table& t, std::int64_t row) const {
    const std::size_t r = checked(row);
    t.text(labels.trial[r]).num(k[r]).text(subject_name(labels.subject[r]));
  }

  void cycles() {
    auto t = table("cycles", {"trial", "cycle", "subject", "start", "stop", "frames", "row"});
    for (std::size_t i = 0; i < labels.trial.size(); ++i) {
      cycle_cells(t, static_cast<std::int64_t>(i));
      t.num(labels.start[i])
          .num(labels.stop[i])
          .num(labels.stop[i] - labels.start[i])
          .num(static_cast<std::int64_t>(i));
      t.row();
    }
    done(t);
    if (!st.exists("/cycles/discarded/trial")) return;
    const auto dt = st.read_strings("/cycles/discarded/trial");
    const auto ds = st.read_i64("/cycles/discarded/start").data, de = st.read_i64("/cycles/discarded/stop").data;
    const auto why = st.read_strings("/cycles/discarded/reason");
    auto d = table("cycles_discarded", {"trial", "subject", "start", "stop", "frames", "reason"});
    for (std::size_t i = 0; i < dt.size(); ++i) {
      const std::string sub = dt[i].substr(0, dt[i].find('_'));
      d.text(dt[i]).text(sub).num(ds.at(i)).num(de.at(i)).num(de.at(i) - ds.at(i)).text(why.at(i));
      d.row();
    }
    done(d);
  }

  void postures() {
    const RowMatrix data = st.read_rows("/postures/data", kPostureDim);
    const RowMatrix closing = st.read_rows("/postures/closing", kPostureDim);
    const auto off = st.read_i64("/postures/offsets").data;
    if (off.size() != labels.trial.size() + 1 || static_cast<std::size_t>(closing.rows()) != labels.trial.size())
      throw StoreError(st.path() + ": /postures does not match /cycles (damaged store?)");
    auto t = table("postures", with({"trial", "cycle", "subject", "frame"}, posture_column_names()));
    auto c = table("postures_closing", with({"trial", "cycle", "subject", "frame"}, posture_column_names()));
    for (std::size_t i = 0; i < labels.trial.size(); ++i) {
      for (std::int64_t r = off[i]; r < off[i + 1]; ++r) {
        cycle_cells(t, static_cast<std::int64_t>(i));
        t.num(labels.start[i] + (r - off[i]));
        for (int j = 0; j < kPostureDim; ++j) t.num(data(r, j));
        t.row();
      }
      cycle_cells(c, static_cast<std::int64_t>(i));
      c.num(labels.stop[i]);
      for (int j = 0; j < kPostureDim; ++j) c.num(closing(static_cast<Eigen::Index>(i), j));
      c.row();
    }
    done(t);
    done(c);
  }

  void pca() {
    const Pca p = read_pca(st);
    auto t = table("pca", with({"component", "eigenvalue", "explained_variance_ratio"}, posture_column_names()));
    t.text("mean").empty().empty();
    for (int j = 0; j < kPostureDim; ++j) t.num(p.mean[j]);
    t.row();
    for (Eigen::Index c = 0; c < p.components.rows(); ++c) {
      t.text("pc" + std::to_string(c + 1)).num(p.eigenvalues[c]).num(p.explained_variance_ratio[c]);
      for (int j = 0; j < kPostureDim; ++j) t.num(p.components(c, j));
      t.row();
    }
    done(t);
  }

  void joints(const std::string& only) {
    Strings cols{"trial", "subject", "frame"};
    for (const auto& j : kJointNames)
      for (const char* x : {"_x", "_y", "_z"}) cols.push_back(std::string(j) + x);
    if (!st.exists("/trials")) return;
    auto t = table("joints", cols);
    for (const auto& trial : st.list("/trials")) {
      if (!only.empty() && trial != only) continue;
      const std::string g = "/trials/" + trial;
      if (!st.exists(g + "/joints")) continue;
      const RowMatrix xyz = st.read_rows(g + "/joints", 3 * kJoints);
      const std::string sub = subject_name(static_cast<int>(st.read_attr_i64(g, "subject")));
      for (Eigen::Index f = 0; f < xyz.rows(); ++f) {
        t.text(trial).text(sub).num(static_cast<std::int64_t>(f));
        for (Eigen::Index j = 0; j < xyz.cols(); ++j) t.num(xyz(f, j));
        t.row();
      }
    }
    done(t);
  }

  void sync(const std::string& key) {
    const SyncResult r = read_sync_group(st, key);
    const int F = r.params.F, b = r.params.b;
    const std::string base = "sync." + key + ".";
    auto cy = table(base + "cycles", {"set", "trial", "cycle", "subject", "is_median"});
    auto di = table(base + "distance",
                    {"set", "base_trial", "base_cycle", "base_subject", "trial", "cycle", "subject", "distance"});
    auto re = table(base + "resampled", with({"set", "trial", "cycle", "subject", "phase"}, pc_columns(b)));
    auto sy =
        table(base + "synchronized", with({"set", "trial", "cycle", "subject", "phase", "disparity"}, pc_columns(b)));
    for (const auto& [name, s] : r.sets) {
      const std::size_t N = s.cycles.size();
      for (std::size_t n = 0; n < N; ++n) {
        cy.text(name);
        cycle_cells(cy, s.cycles[n]);
        cy.flag(static_cast<std::int64_t>(n) == s.median).row();
        const bool kept = static_cast<std::size_t>(s.distance.rows()) == N;  // sync --distances none: no rows
        for (std::size_t m = 0; kept && m < N; ++m) {
          di.text(name);
          cycle_cells(di, s.cycles[n]);
          cycle_cells(di, s.cycles[m]);
          di.num(s.distance(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(m))).row();
        }
        for (int p = 0; p < F; ++p) {
          re.text(name);
          cycle_cells(re, s.cycles[n]);
          re.num(p);
          sy.text(name);
          cycle_cells(sy, s.cycles[n]);
          sy.num(p).num(s.disparity.at(n * static_cast<std::size_t>(F) + static_cast<std::size_t>(p)));
          for (int j = 0; j < b; ++j) {
            re.num(s.resampled(static_cast<Eigen::Index>(n), p * b + j));
            sy.num(s.synchronized(static_cast<Eigen::Index>(n), p * b + j));
          }
          re.row();
          sy.row();
        }
      }
    }
    for (auto* t : {&cy, &di, &re, &sy}) done(*t);
  }

  void models(const std::string& key) {
    const std::string g = "/models/" + key;
    Strings names;
    for (const auto& n : st.list(g))
      if (st.is_group(g + "/" + n)) names.push_back(n);
    if (names.empty()) return;
    const auto b = static_cast<std::size_t>(st.shape(g + "/" + names[0] + "/mean").at(1));
    auto t = table("models." + key, with({"model", "statistic", "phase"}, pc_columns(b)));
    auto c = table("models." + key + ".cycles", {"model", "trial", "cycle", "subject"});
    for (const auto& n : names) {
      for (const char* stat : {"mean", "sigma", "direction"}) {
        const RowMatrix m = st.read_matrix(g + "/" + n + "/" + stat);
        for (Eigen::Index p = 0; p < m.rows(); ++p) {
          t.text(n).text(stat).num(static_cast<std::int64_t>(p));
          for (Eigen::Index j = 0; j < m.cols(); ++j) t.num(m(p, j));
          t.row();
        }
      }
      for (const auto row : st.read_i64(g + "/" + n + "/cycles").data) {
        c.text(n);
        cycle_cells(c, row);
        c.row();
      }
    }
    done(t);
    done(c);
  }

  void analysis(const std::string& key) {
    const std::string g = "/analysis/" + key;
    const auto rows = st.read_i64(g + "/cycles").data;
    const Strings limbs = split(st.read_attr_string(g, "limbs"));
    const auto shape = st.shape(g + "/cosines");  // [P, L, F, 3]
    const auto P = static_cast<std::size_t>(shape.at(0)), L = static_cast<std::size_t>(shape.at(1)),
               F = static_cast<std::size_t>(shape.at(2));
    if (P != rows.size() || L != limbs.size())
      throw StoreError(st.path() + ": " + g + "/cosines does not match its cycles and limbs (damaged store?)");
    const auto cos = st.read_f64(g + "/cosines").data;
    const std::string base = "analysis." + key + ".";
    auto ct = table(base + "cosines", {"performance", "trial", "cycle", "subject", "limb", "phase", "x", "y", "z"});
    for (std::size_t i = 0; i < P; ++i)
      for (std::size_t l = 0; l < L; ++l)
        for (std::size_t p = 0; p < F; ++p) {
          ct.num(static_cast<std::int64_t>(i));
          cycle_cells(ct, rows[i]);
          ct.text(limbs[l]).num(static_cast<std::int64_t>(p));
          for (std::size_t x = 0; x < 3; ++x) ct.num(cos.at(((i * L + l) * F + p) * 3 + x));
          ct.row();
        }
    done(ct);
    const auto pairs = st.read_i64(g + "/pairs").data;
    const auto ang = st.read_f64(g + "/angles").data;
    auto at = table(base + "angles", {"performance_a", "trial_a", "cycle_a", "performance_b", "trial_b", "cycle_b",
                                      "limb", "phase", "angle_deg"});
    for (std::size_t q = 0; 2 * q + 1 < pairs.size(); ++q)
      for (std::size_t l = 0; l < L; ++l)
        for (std::size_t p = 0; p < F; ++p) {
          for (std::size_t e = 0; e < 2; ++e) {
            const std::size_t r = checked(rows.at(static_cast<std::size_t>(pairs[2 * q + e])));
            at.num(pairs[2 * q + e]).text(labels.trial[r]).num(k[r]);
          }
          at.text(limbs[l]).num(static_cast<std::int64_t>(p)).num(ang.at((q * L + l) * F + p)).row();
        }
    done(at);
    const auto dev = st.read_f64(g + "/deviation").data;
    const auto norm = st.read_f64(g + "/deviation_norm").data;
    const auto disp = st.read_i32(g + "/disparity").data;
    const std::size_t b = static_cast<std::size_t>(st.shape(g + "/deviation").at(2));
    auto dt = table(
        base + "deviation",
        with({"performance", "trial", "cycle", "subject", "phase", "disparity", "deviation_norm"}, pc_columns(b)));
    for (std::size_t i = 0; i < P; ++i)
      for (std::size_t p = 0; p < F; ++p) {
        dt.num(static_cast<std::int64_t>(i));
        cycle_cells(dt, rows[i]);
        dt.num(static_cast<std::int64_t>(p)).num(disp.at(i * F + p)).num(norm.at(i * F + p));
        for (std::size_t j = 0; j < b; ++j) dt.num(dev.at((i * F + p) * b + j));
        dt.row();
      }
    done(dt);
  }

  void identify(const std::string& key) {
    const IdentifyResult r = read_identify_result(st, key);
    std::optional<XformatCycles> xf;
    if (r.test_cycles == "/xformat") xf = read_xformat(st);
    const std::string base = "identify." + key + ".";
    if (!r.tests_kept) {  // stored without its per-test arrays: no tests table, counts unknown
      auto c = table(base + "confusion", {"true", "predicted", "count", "percent"});
      for (std::size_t i = 0; i < r.subjects.size(); ++i)
        for (std::size_t j = 0; j < r.subjects.size(); ++j) {
          c.text(subject_name(r.subjects[i])).text(subject_name(r.subjects[j])).empty();
          c.num(r.confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j))).row();
        }
      done(c);
      return;
    }
    auto t =
        table(base + "tests", {"test", "trial", "cycle", "true", "predicted", "correct", "score", "repeat", "window"});
    std::map<std::pair<int, int>, std::int64_t> count;
    for (std::size_t i = 0; i < r.tests.size(); ++i) {
      const TestOutcome& o = r.tests[i];
      if (xf) {  // holdout xformat: the rows point into /xformat (trial, index within the reading)
        const auto row = static_cast<std::size_t>(o.cycle);
        if (o.cycle < 0 || row >= xf->trial.size())
          throw StoreError(st.path() + ": /identify/" + key + " tests a cycle /xformat lacks");
        t.num(static_cast<std::int64_t>(i)).text(xf->trial[row] + " " + xf->format[row]).num(xf->index[row]);
      } else {
        const std::size_t row = checked(o.cycle);
        t.num(static_cast<std::int64_t>(i)).text(labels.trial[row]).num(k[row]);
      }
      t.text(subject_name(o.true_subject)).text(subject_name(o.predicted)).flag(o.true_subject == o.predicted);
      t.num(o.score).num(o.repeat).num(o.window).row();
      count[{o.true_subject, o.predicted}]++;
    }
    done(t);
    auto c = table(base + "confusion", {"true", "predicted", "count", "percent"});
    for (std::size_t i = 0; i < r.subjects.size(); ++i)
      for (std::size_t j = 0; j < r.subjects.size(); ++j) {
        const auto it = count.find({r.subjects[i], r.subjects[j]});
        c.text(subject_name(r.subjects[i])).text(subject_name(r.subjects[j]));
        c.num(it == count.end() ? std::int64_t{0} : it->second);
        c.num(r.confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j))).row();
      }
    done(c);
  }

  /// One row per stored identification: its name, parameters, accuracies and id.
  void identify_results(const Strings& keys) {
    auto t = table("identify_results", {"name", "protocol", "b", "mu", "D", "F", "boundary", "alpha", "d", "covariance",
                                        "pca_scope", "holdout", "excluded_subjects", "tests", "accuracy",
                                        "mean_class_accuracy", "seconds", "identify_key"});
    for (const auto& key : keys) {
      const IdentifyResult r = read_identify_result(st, key);
      std::string ex;
      for (int s : r.params.exclude) ex += (ex.empty() ? "" : ",") + subject_name(s);
      t.text(result_name(r)).text(protocol_name(r.params.protocol)).num(r.sync.b).num(r.sync.mu).num(r.sync.D);
      t.num(r.sync.F).text(boundary_name(r.sync.boundary)).num(r.params.alpha).num(r.params.d);
      t.text(covariance_name(r.params.covariance)).text(pca_scope_name(r.params.pca_scope));
      t.text(holdout_name(r.params.holdout)).text(ex).num(static_cast<std::int64_t>(r.test_count()));
      t.num(r.accuracy).num(r.mean_class_accuracy).num(r.seconds).text(key).row();
    }
    done(t);
  }

  void sweeps(const std::string& only) {
    for (const auto& tbl : read_sweep_tables(st))
      if (only.empty() || tbl.key == only)
        files.push_back(write_sweep_table(st, tbl, dir / ("sweeps." + tbl.key + ".csv")));
  }

  void augment() {
    if (!st.exists("/augment/source_cycle")) return;
    const auto src = st.read_i64("/augment/source_cycle").data;
    auto t = table("augment", {"trial", "cycle", "subject", "source_row"});
    for (std::size_t i = 0; i < src.size(); ++i) {
      cycle_cells(t, static_cast<std::int64_t>(i));
      t.num(src[i]).row();
    }
    done(t);
  }
};

Strings keys_of(const Store& st, const std::string& group, const std::string& key) {
  if (!key.empty()) return {key};
  return st.exists(group) ? st.list(group) : Strings{};
}

}  // namespace

std::vector<std::string> export_tables(const std::string& store, const std::string& what, const std::string& dir) {
  const Store st = Store::open_read(store);
  const std::string path = export_path(st, what);
  const Strings parts = split(path.substr(1), '/');
  const std::string top = path == "/" ? "" : parts[0], key = parts.size() > 1 ? parts[1] : "";
  static const Strings kTops{"cycles", "postures", "pca",    "trials",  "sync", "models",
                             "analysis", "identify", "sweeps", "augment", "gait"};
  if (!top.empty() && std::find(kTops.begin(), kTops.end(), top) == kTops.end())
    throw UsageError("--what " + what + ": no table is made from /" + top +
                     " (tables: cycles, postures, pca, trials, "
                     "sync, models, analysis, identify, sweeps, augment, gait); --raw writes its datasets as they are");
  fs::create_directories(dir);
  Strings files;
  Exporter ex(st, dir, files);
  const bool all = top.empty();
  if (all || top == "cycles") ex.cycles();
  if ((all || top == "postures") && st.exists("/postures/data")) ex.postures();
  if ((all || top == "pca") && st.exists("/pca/mean")) ex.pca();
  if (all || top == "trials") ex.joints(top == "trials" ? key : "");
  if (all || top == "sync")
    for (const auto& k : keys_of(st, "/sync", top == "sync" ? key : "")) ex.sync(k);
  if (all || top == "models")
    for (const auto& k : keys_of(st, "/models", top == "models" ? key : "")) ex.models(k);
  if (all || top == "analysis")
    for (const auto& k : keys_of(st, "/analysis", top == "analysis" ? key : "")) ex.analysis(k);
  if (all || top == "identify") {
    const Strings keys = keys_of(st, "/identify", top == "identify" ? key : "");
    for (const auto& k : keys) ex.identify(k);
    if (!keys.empty()) ex.identify_results(keys);
  }
  if (all || top == "sweeps") ex.sweeps(top == "sweeps" ? key : "");
  if (all || top == "augment") ex.augment();
  if ((all && st.exists("/gait")) || top == "gait")
    for (const auto& f : export_gait_tables(st, dir)) files.push_back(f);
  return files;
}

}  // namespace gaitflow
