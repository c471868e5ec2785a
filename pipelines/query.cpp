// Query mode (`identify --query`, method.md §10 and "Open-set identification"): new trials named
// against the per-subject models of the whole training set, planned through the stage graph like
// every other command. A cycle (and a trial: the mean of its cycles' scores) is named by its best
// model when its normalised statistic reaches the threshold `train` calibrated (or
// --reject-below), and `unknown` otherwise; a trial without a usable cycle is `none`, with why.
// With --protocol subseq-all --fusion vote|sum an accepted cycle is named instead by its windows
// of d postures (score_windows_all, as identify scores them), a trial by every window of its
// cycles; accept/reject stays on the calibrated full-cycle statistic.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "nodes/resample.hpp"
#include "pipelines/detail/gallery.hpp"
#include "pipelines/detail/identify_units.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/openset.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

using namespace identify_detail;

namespace {

/// Statistic, best subject and margin of one score vector.
void decide(const std::vector<double>& scores, ScoreNorm norm, int F, const CohortStats& cohort,
            const std::vector<int>& subjects, double& statistic, std::string& best, double& margin, double world) {
  const NormalisedScore n = normalise_scores(scores, norm, F, &cohort, world);
  statistic = n.statistic;
  best = n.best >= 0 ? subject_name(subjects[static_cast<std::size_t>(n.best)]) : "";
  margin = normalise_scores(scores, ScoreNorm::Margin, F).statistic;
}

std::string upper(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

/// The fused decision of windows `w` (every one scored against every model): the named subject,
/// the votes and mean window score per subject.
void fuse_windows(const std::vector<TestOutcome>& w, const std::vector<std::int32_t>& subjects, Fusion f,
                  std::string& named, std::vector<int>& votes, std::vector<double>& scores, int& windows) {
  const std::vector<TrialOutcome> o = fuse_trials(w, std::vector<std::string>(w.size(), "q"), subjects, f);
  if (o.size() != 1) throw std::logic_error("fuse_windows: one decision expected");
  named = subject_name(o.front().predicted);
  votes = o.front().votes;
  scores = o.front().scores;
  windows = static_cast<int>(w.size());
}

}  // namespace

QueryResult run_query(const QueryOptions& opt) {
  if (opt.has_reject && !std::isfinite(opt.reject_below))
    throw UsageError("--reject-below must be a finite number (a score; got " + key_number(opt.reject_below) + ")");
  const Protocol protocol = opt.params.protocol;
  const Fusion fusion = opt.params.fusion;
  if (fusion != Fusion::None && protocol != Protocol::SubseqAll)
    throw UsageError(std::string("--query --fusion ") + fusion_name(fusion) + " fuses the windows of each query cycle: " +
                     "it needs --protocol subseq-all (got " + protocol_name(protocol) + ")");
  if (fusion == Fusion::None && protocol != Protocol::FullCycle)
    throw UsageError(std::string("--query --protocol ") + protocol_name(protocol) +
                     ": a query is named by its full cycles (the default), or by the vote or sum of its windows "
                     "with --protocol subseq-all --fusion vote|sum");
  QueryResult out;
  out.fusion = fusion_name(fusion);
  if (fusion != Fusion::None) out.d = opt.params.d;
  const std::vector<TrialSpec> specs = collect_motion_files(opt.paths, opt.format, out.skipped, opt.markers);
  if (specs.empty()) throw DataError("--query: no motion files found" + std::string(out.skipped.empty() ? "" : " (every file was skipped)"));

  const ReadScope scope;  // what this command reads must still hold when it writes
  Gallery g = load_gallery(opt.store, opt.sync, opt.model, opt.params, opt.threads);
  if (opt.norm == static_cast<int>(ScoreNorm::World) ||
      (opt.norm < 0 && read_calibration(Store::open_read(opt.store), g.plan.key, kDefaultScoreNorm, false).norm ==
                           ScoreNorm::World))  // the world model too (the all-scope sync's distances)
    g = load_gallery(opt.store, opt.sync, opt.model, opt.params, opt.threads, true);
  const Space& sp = *g.space;
  out.subjects.assign(g.ctx.eligible.begin(), g.ctx.eligible.end());
  out.training_formats = g.formats;
  Calibration cal;
  {
    const Store in = Store::open_read(opt.store);
    cal = read_calibration(in, g.plan.key, opt.norm >= 0 ? static_cast<ScoreNorm>(opt.norm) : kDefaultScoreNorm,
                           opt.norm >= 0);
  }
  ScoreNorm norm = cal.found ? cal.norm : opt.norm >= 0 ? static_cast<ScoreNorm>(opt.norm) : kDefaultScoreNorm;
  std::string norm_note;
  if (!cal.found && norm == ScoreNorm::GNorm) {
    norm = ScoreNorm::Raw;  // G-norm needs the genuine statistics only the calibration computes
    norm_note = " (gnorm needs the calibration: raw scores used)";
  }
  out.norm = score_norm_name(norm);
  CohortStats cohort = cal.cohort;
  if (norm == ScoreNorm::ZNorm && cohort.mean.size() != g.models.size()) {
    // No calibration stored: the Z-norm cohort of every model from the enrolled cycles of the others.
    const std::size_t S = g.models.size();
    std::vector<double> sum(S, 0.0), sq(S, 0.0), n(S, 0.0);
    for (std::size_t i = 0; i < g.ctx.subject.size(); ++i) {
      const auto it = std::find(g.ctx.eligible.begin(), g.ctx.eligible.end(), g.ctx.subject[i]);
      if (it == g.ctx.eligible.end()) continue;
      const std::vector<double> s = gallery_scores(g, sp.resampled.row(static_cast<Eigen::Index>(i)).data());
      for (std::size_t k = 0; k < S; ++k)
        if (g.ctx.eligible[k] != g.ctx.subject[i]) {
          sum[k] += s[k];
          sq[k] += s[k] * s[k];
          n[k] += 1;
        }
    }
    cohort = {};
    for (std::size_t k = 0; k < S; ++k) {
      const double m = n[k] > 0 ? sum[k] / n[k] : 0.0;
      cohort.mean.push_back(m);
      cohort.sd.push_back(n[k] > 1 ? std::sqrt(std::max(sq[k] / n[k] - m * m, 0.0)) : 1.0);
    }
  }
  if (opt.has_reject) {
    out.has_threshold = true;
    out.cycle_threshold = out.trial_threshold = opt.reject_below;
    out.threshold_source = "--reject-below";
  } else if (cal.found) {
    out.has_threshold = true;
    out.cycle_threshold = cal.cycle_threshold;
    out.trial_threshold = cal.trial_threshold;
    out.threshold_source = cal.source;
  } else {
    out.threshold_source = "none: no threshold is calibrated for these models (run `gaitflow train` or "
                           "`gaitflow openset` on this store), so every query is named by its " +
                           std::string(fusion != Fusion::None ? "windows' " + out.fusion : "best model") + norm_note;
  }

  std::vector<TrialResult> trials(specs.size());
  std::vector<std::string> failed(specs.size());
  run_in_arena(opt.threads, [&] {
    graph_for_each(specs.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t i) {
      trials[i].joints = load_joints(specs[i]);  // a malformed file stops the command (its own message)
      trials[i].spec = specs[i];
      try {
        split_cycles(trials[i], PostureFrame::Heading);
      } catch (const DataError& e) {
        failed[i] = e.what();  // every cycle implausible: this trial is `none`, the others go on
      }
    });
  });
  const std::vector<int>& subjects = g.ctx.eligible;
  const std::vector<std::int32_t> subjects32(subjects.begin(), subjects.end());
  for (std::size_t t = 0; t < trials.size(); ++t) {
    const TrialResult& tr = trials[t];
    QueryTrial qt;
    qt.trial = tr.spec.id;
    qt.format = format_name(tr.spec.format);
    double cycle_threshold = out.cycle_threshold, trial_threshold = out.trial_threshold;
    if (std::find(g.formats.begin(), g.formats.end(), qt.format) == g.formats.end()) {
      std::string trained;
      for (const auto& f : g.formats) trained += (trained.empty() ? "" : "+") + upper(f);
      const auto cross = cal.cross.find(qt.format);
      const bool use_cross = !opt.has_reject && cal.found && cross != cal.cross.end();
      if (use_cross) {
        cycle_threshold = cross->second.first;
        trial_threshold = cross->second.second;
      }
      out.warnings.push_back(
          tr.spec.path + " is " + upper(qt.format) +
          (tr.spec.format == Format::C3d ? " (joints from the marker set '" + opt.markers + "', --markers)" : "") +
          " but the models were trained on " + trained + ": " +
          (use_cross ? "the cross-format threshold calibrated on " + upper(qt.format) +
                           " copies of training trials (openset --cross-format) is used"
                     : "scores across formats are not comparable with the training data's, and no cross-format "
                       "threshold is calibrated" +
                           std::string(opt.has_reject ? "" : " (the " + trained + " one is used)")));
    }
    if (!failed[t].empty() || tr.cycles.empty()) {
      qt.predicted = "none";
      if (!failed[t].empty()) {
        qt.reason = failed[t];
      } else {
        std::ostringstream why;
        why << "no complete walking cycle found";
        if (!tr.discarded.empty()) {
          why << " (" << tr.discarded.size() << " discarded:";
          for (const auto& d : tr.discarded) why << " frames " << d.start << "-" << d.stop << " " << d.reason << ";";
          why.seekp(-1, std::ios_base::end);
          why << ")";
        }
        qt.reason = why.str();
      }
      out.trials.push_back(qt);
      continue;
    }
    std::vector<double> fused(subjects.size(), 0.0);
    std::vector<TestOutcome> trial_windows;  // every window of the trial's cycles (--fusion)
    double fused_world = 0;
    for (std::size_t c = 0; c < tr.cycles.size(); ++c) {
      const RowMatrix x = project_and_resample(*g.pca, tr.postures[c], sp.b, sp.F);
      QueryCycle qc;
      qc.trial = tr.spec.id;
      qc.start = tr.cycles[c].start;
      qc.stop = tr.cycles[c].stop;
      qc.index = static_cast<int>(c);
      qc.name = cycle_name(qc.trial, qc.index, qc.start, qc.stop);
      qc.scores = gallery_scores(g, x.data());
      qc.score = normalise_scores(qc.scores, ScoreNorm::Raw, sp.F).statistic;
      const double world = g.world ? world_score(g, *g.world, x.data()) : std::numeric_limits<double>::quiet_NaN();
      fused_world += world / static_cast<double>(tr.cycles.size());
      decide(qc.scores, norm, sp.F, cohort, subjects, qc.statistic, qc.best, qc.margin, world);
      if (fusion != Fusion::None) {
        const std::vector<TestOutcome> w = score_windows_all(g.ctx, sp, x.data(), g.models);
        fuse_windows(w, subjects32, fusion, qc.fused, qc.window_votes, qc.window_scores, qc.windows);
        trial_windows.insert(trial_windows.end(), w.begin(), w.end());
      }
      const std::string& named = fusion != Fusion::None ? qc.fused : qc.best;
      qc.predicted = out.has_threshold && qc.statistic < cycle_threshold ? "unknown" : named;
      qt.votes[qc.predicted]++;
      for (std::size_t k = 0; k < fused.size(); ++k) fused[k] += qc.scores[k] / static_cast<double>(tr.cycles.size());
      out.cycles.push_back(qc);
    }
    qt.scores = fused;
    decide(fused, norm, sp.F, cohort, subjects, qt.statistic, qt.best, qt.margin, fused_world);
    if (fusion != Fusion::None)
      fuse_windows(trial_windows, subjects32, fusion, qt.fused, qt.window_votes, qt.window_scores, qt.windows);
    if (out.has_threshold && qt.statistic < trial_threshold) {
      qt.predicted = "unknown";
      std::ostringstream why;
      why << "best model " << qt.best << " scores " << qt.statistic << " (" << out.norm << ", full cycles), below "
          << "the threshold " << trial_threshold;
      if (fusion != Fusion::None) why << " (the windows' " << out.fusion << " names " << qt.fused << ")";
      qt.reason = why.str();
    } else {
      qt.predicted = fusion != Fusion::None ? qt.fused : qt.best;
    }
    out.trials.push_back(qt);
  }
  return out;
}

}  // namespace gaitflow
