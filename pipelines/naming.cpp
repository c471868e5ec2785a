#include "pipelines/naming.hpp"

#include <stdexcept>

#include "engine/config.hpp"
#include "engine/store.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sweep.hpp"

namespace gaitflow {

std::vector<int> cycles_in_trial(const CycleLabels& l) {
  std::vector<int> k(l.trial.size(), 0);
  for (std::size_t i = 1; i < l.trial.size(); ++i)
    if (l.trial[i] == l.trial[i - 1]) k[i] = k[i - 1] + 1;  // cycles are grouped by trial (docs/store.md)
  return k;
}

std::string cycle_name(const std::string& trial, int k, std::int64_t start, std::int64_t stop) {
  return trial + " cycle " + std::to_string(k) + " (frames " + std::to_string(start) + "\u2013" +
         std::to_string(stop - 1) + ")";
}

std::string cycle_name(const CycleLabels& l, std::int64_t row) {
  if (row < 0 || static_cast<std::size_t>(row) >= l.trial.size())
    throw std::out_of_range("cycle_name: row " + std::to_string(row) + " of " + std::to_string(l.trial.size()));
  const auto r = static_cast<std::size_t>(row);
  int k = 0;
  for (std::size_t i = r; i > 0 && l.trial[i - 1] == l.trial[r]; --i) ++k;
  return cycle_name(l.trial[r], k, l.start[r], l.stop[r]);
}

std::string result_name(const IdentifyParams& p, const SyncParams& s, ModelEnds ends,
                        const std::set<std::string>& shown) {
  const IdentifyParams dp;
  const SyncParams ds;
  auto show = [&](const char* name, bool differs) { return differs || shown.count(name) > 0; };
  std::string n = std::string(protocol_name(p.protocol)) + " b" + std::to_string(s.b) + " D" + std::to_string(s.D) +
                  " mu" + key_number(s.mu) + " alpha" + key_number(p.alpha);
  if (show("F", false)) n += " F" + std::to_string(s.F);
  if (show("d", p.d != dp.d)) n += " d" + std::to_string(p.d);
  if (show("boundary", s.boundary != ds.boundary)) n += std::string(" ") + boundary_name(s.boundary);
  if (show("covariance", p.covariance != dp.covariance)) n += std::string(" cov-") + covariance_name(p.covariance);
  if (show("pca_scope", p.pca_scope != dp.pca_scope)) n += std::string(" pca-") + pca_scope_name(p.pca_scope);
  if (show("holdout", p.holdout != dp.holdout)) n += std::string(" holdout-") + holdout_name(p.holdout);
  if (show("fusion", p.fusion != dp.fusion))
    n += std::string(" fusion-") + fusion_name(p.fusion) + (p.fusion_unit == FusionUnit::Cycle ? "-cycle" : "");
  if (p.protocol == Protocol::Subseq && show("repeats", p.repeats != dp.repeats)) n += " R" + std::to_string(p.repeats);
  if (p.protocol == Protocol::KFold && show("folds", p.folds != dp.folds)) n += " K" + std::to_string(p.folds);
  if ((p.protocol == Protocol::Subseq || p.protocol == Protocol::KFold) && show("seed", p.seed != dp.seed))
    n += " seed" + std::to_string(p.seed);
  if (show("ends", ends != ModelEnds::Periodic)) n += std::string(" ") + ends_name(ends);
  if (show("exclude", p.exclude != dp.exclude)) {
    std::string ex;
    for (int v : p.exclude) ex += (ex.empty() ? "" : ",") + subject_name(v);
    n += " excl-" + (ex.empty() ? std::string("none") : ex);
  }
  return n;
}

std::string result_name(const IdentifyResult& r) {
  const std::string head = r.key.substr(0, r.key.find("__"));  // identify_key: "_splice<w>" before "__"
  return result_name(r.params, r.sync,
                     head.find("_splice") != std::string::npos ? ModelEnds::Splice : ModelEnds::Periodic);
}

std::string stored_result_name(const Store& st, const std::string& key) {
  return result_name(read_identify_result(st, key));
}

std::string sweep_name(const std::string& protocol, const std::string& grid) {
  return protocol + " sweep" + (grid.empty() ? "" : " " + grid);
}

std::vector<std::string> sweep_row_names(const Store& st, const SweepTable& t) {
  const std::string g = "/sweeps/" + t.key;
  IdentifyParams base;
  if (t.protocol != "?") base.protocol = parse_protocol(t.protocol);
  if (st.has_attr(g, "repeats")) base.repeats = static_cast<int>(st.read_attr_i64(g, "repeats"));
  if (st.has_attr(g, "folds")) base.folds = static_cast<int>(st.read_attr_i64(g, "folds"));
  if (st.has_attr(g, "seed")) base.seed = static_cast<std::uint64_t>(st.read_attr_i64(g, "seed"));
  if (st.has_attr(g, "excluded_subjects")) {
    base.exclude.clear();
    for (const auto& s : split(st.read_attr_string(g, "excluded_subjects"), ','))
      if (!s.empty()) base.exclude.push_back(std::stoi(s));
  }
  const ModelEnds ends = st.has_attr(g, "ends") ? parse_ends(st.read_attr_string(g, "ends")) : ModelEnds::Periodic;
  // The parameters the table varies are shown in every row's name.
  std::set<std::string> varies;
  for (std::size_t c = 0; c < t.columns.size(); ++c)
    for (const auto& row : t.cells)
      if (row[c] != t.cells.front()[c]) varies.insert(t.columns[c]);
  std::vector<std::string> names;
  for (const auto& row : t.cells) {
    IdentifyParams p = base;
    SyncParams s;
    for (std::size_t c = 0; c < t.columns.size(); ++c) {
      const std::string& col = t.columns[c];
      const std::string& v = row[c];
      if (col == "mu") s.mu = std::stod(v);
      else if (col == "D") s.D = std::stoi(v);
      else if (col == "b") s.b = std::stoi(v);
      else if (col == "F") s.F = std::stoi(v);
      else if (col == "boundary") s.boundary = parse_boundary(v);
      else if (col == "alpha") p.alpha = std::stod(v);
      else if (col == "d") p.d = std::stoi(v);
      else if (col == "covariance") p.covariance = parse_covariance(v);
      else if (col == "pca_scope") p.pca_scope = parse_pca_scope(v);
      else if (col == "holdout") p.holdout = parse_holdout(v);
    }
    names.push_back(result_name(p, s, ends, varies));
  }
  return names;
}

}  // namespace gaitflow
