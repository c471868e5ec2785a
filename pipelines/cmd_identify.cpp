// `gaitflow identify`: the leave-one-out protocols, or query mode.
#include <iomanip>
#include <iostream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "pipelines/cli.hpp"
#include "engine/json.hpp"
#include "engine/store.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/openset.hpp"
#include "pipelines/identify_protocols.hpp"
#include "pipelines/report_text.hpp"

namespace gaitflow::cli {

namespace {

void json_scores(std::ostream& out, const std::vector<std::int32_t>& subjects, const std::vector<double>& scores) {
  out << "{";
  for (std::size_t k = 0; k < scores.size() && k < subjects.size(); ++k)
    out << (k ? ", " : "") << "\"" << subject_name(subjects[k]) << "\": " << scores[k];
  out << "}";
}

void json_strings(std::ostream& out, const std::vector<std::string>& v) {
  out << "[";
  for (std::size_t i = 0; i < v.size(); ++i) out << (i ? ", " : "") << "\"" << json_escape(v[i]) << "\"";
  out << "]";
}

/// The windows' decision of a query cycle or trial (--fusion sum|vote), as a JSON member.
void json_windows(std::ostream& out, const std::vector<std::int32_t>& subjects, const std::string& named, int windows,
                  const std::vector<int>& votes, const std::vector<double>& scores) {
  out << ", \"windows\": {\"named\": \"" << named << "\", \"count\": " << windows << ", \"votes\": {";
  for (std::size_t k = 0; k < votes.size() && k < subjects.size(); ++k)
    out << (k ? ", " : "") << "\"" << subject_name(subjects[k]) << "\": " << votes[k];
  out << "}, \"scores\": ";
  json_scores(out, subjects, scores);
  out << "}";
}

/// How a query is named and accepted (stated in the text and the JSON output).
std::string query_decision(const QueryResult& q) {
  if (q.fusion == "none")
    return "named by the best full-cycle score (a trial: its cycles' mean score vector); accepted when the full-cycle "
           "statistic reaches the threshold";
  return "named by the " + q.fusion + " of the windows of d = " + std::to_string(q.d) +
         " postures (a cycle: its windows, --fusion-unit cycle; a trial: every window of its cycles, --fusion-unit "
         "trial); accepted only when the full-cycle statistic reaches the threshold (else unknown, whatever the " +
         q.fusion + ")";
}

/// The windows that voted for `named` (under sum it need not be the most voted).
int votes_for(const std::vector<std::int32_t>& subjects, const std::vector<int>& votes, const std::string& named) {
  for (std::size_t k = 0; k < votes.size() && k < subjects.size(); ++k)
    if (subject_name(subjects[k]) == named) return votes[k];
  return 0;
}

void print_query(const QueryResult& q, bool json, std::ostream& out) {
  for (const auto& w : q.warnings) std::cerr << "warning: " << w << "\n";
  for (const auto& s : q.skipped) std::cerr << "skipped " << s << "\n";
  if (json) {
    out << std::setprecision(10) << "{\"cycles\": [";
    for (std::size_t i = 0; i < q.cycles.size(); ++i) {
      const auto& c = q.cycles[i];
      out << (i ? ", " : "") << "{\"trial\": \"" << json_escape(c.trial) << "\", \"cycle\": " << c.index
          << ", \"name\": \"" << json_escape(c.name) << "\", \"start\": " << c.start << ", \"stop\": " << c.stop
          << ", \"predicted\": \"" << c.predicted << "\", \"score\": " << c.score << ", \"best\": \"" << c.best
          << "\", \"statistic\": " << c.statistic << ", \"margin\": " << c.margin << ", \"scores\": ";
      json_scores(out, q.subjects, c.scores);
      if (c.windows > 0) json_windows(out, q.subjects, c.fused, c.windows, c.window_votes, c.window_scores);
      out << "}";
    }
    out << "], \"trials\": [";
    for (std::size_t i = 0; i < q.trials.size(); ++i) {
      const auto& t = q.trials[i];
      out << (i ? ", " : "") << "{\"trial\": \"" << json_escape(t.trial) << "\", \"predicted\": \"" << t.predicted
          << "\", \"reason\": \"" << json_escape(t.reason) << "\", \"format\": \"" << t.format << "\", \"votes\": {";
      bool first = true;
      for (const auto& [name, n] : t.votes) {
        out << (first ? "" : ", ") << "\"" << name << "\": " << n;
        first = false;
      }
      out << "}";
      if (!t.scores.empty()) {
        out << ", \"best\": \"" << t.best << "\", \"statistic\": " << t.statistic << ", \"margin\": " << t.margin
            << ", \"scores\": ";
        json_scores(out, q.subjects, t.scores);
        if (t.windows > 0) json_windows(out, q.subjects, t.fused, t.windows, t.window_votes, t.window_scores);
      }
      out << "}";
    }
    out << "], \"fusion\": \"" << q.fusion << "\", \"d\": " << q.d << ", \"decision\": \""
        << json_escape(query_decision(q)) << "\", \"accept_on\": \"full-cycle statistic\", \"norm\": \"" << q.norm
        << "\", \"threshold\": ";
    if (q.has_threshold)
      out << "{\"cycle\": " << q.cycle_threshold << ", \"trial\": " << q.trial_threshold << ", \"source\": \""
          << json_escape(q.threshold_source) << "\"}";
    else out << "null";
    out << ", \"threshold_note\": \"" << json_escape(q.has_threshold ? "" : q.threshold_source) << "\"";
    out << ", \"training_formats\": ";
    json_strings(out, q.training_formats);
    out << ", \"warnings\": ";
    json_strings(out, q.warnings);
    out << ", \"skipped\": ";
    json_strings(out, q.skipped);
    out << "}\n";
    return;
  }
  const bool fused = q.fusion != "none";
  out << "cycle                              predicted      score  " << std::setw(9) << q.norm << "   best"
      << (fused ? "   windows' " + q.fusion : "") << "\n";
  for (const auto& c : q.cycles) {
    // cycle_name holds one 3-byte en dash: pad by characters, not bytes
    const std::size_t width = c.name.size() - 2;
    out << c.name << std::string(width < 34 ? 34 - width : 1, ' ') << std::setw(10) << c.predicted << std::setw(11)
        << std::fixed << std::setprecision(2) << c.score << std::setw(11) << c.statistic << "   " << c.best;
    if (c.windows > 0) out << "     " << c.fused << " (" << votes_for(q.subjects, c.window_votes, c.fused) << "/" << c.windows << ")";
    out << "\n";
  }
  for (const auto& t : q.trials) {
    out << "trial " << t.trial << ": " << t.predicted << " (cycles' votes:";
    for (const auto& [name, n] : t.votes) out << " " << name << "=" << n;
    out << ")";
    if (t.windows > 0)
      out << " (windows' " << q.fusion << ": " << t.fused << ", " << votes_for(q.subjects, t.window_votes, t.fused)
          << "/" << t.windows << " windows)";
    if (!t.reason.empty()) out << ": " << t.reason;
    out << "\n";
  }
  out << "decision: " << query_decision(q) << "\n";
  if (q.has_threshold)
    out << "threshold (" << q.norm << "): cycles " << std::setprecision(3) << q.cycle_threshold << ", trials "
        << q.trial_threshold << "; " << q.threshold_source << "\n";
  else out << "threshold: " << q.threshold_source << "\n";
}

}  // namespace

void add_identify_commands(CLI::App& app, Action& action) {
  struct Opts {
    IdentifyOptions o;
    Format format = Format::Auto;
    std::string exclude = "55";
    std::vector<std::string> query;
    std::string markers = kQueryMarkers;
    bool json = false, force = false, compare = false;
    double reject = 0;
    ScoreNorm norm = kDefaultScoreNorm;
  };
  auto o = std::make_shared<Opts>();
  o->o.sync.scope = SyncScope::Subject;  // the default shown; any other is refused
  CLI::App* cmd = app.add_subcommand(
      "identify",
      "Gait identification (method.md §10). Leave-one-out protocols over the training set, or --query to\n"
      "name the walker of new trials against the per-subject models.\n"
      "Examples: gaitflow identify --store paper.h5 --protocol fullcycle --alpha 1\n"
      "          gaitflow identify --store paper.h5 --query new/07_12.amc --json");
  add_store_option(cmd, o->o.store);
  add_enum_option(cmd, "--protocol", o->o.params.protocol, kProtocolNames);
  cmd->add_option("--alpha", o->o.params.alpha, "direction weight alpha (0..1e300)")->capture_default_str();
  cmd->add_option("--repeats", o->o.params.repeats, "repetitions R (subseq)")->capture_default_str();
  cmd->add_option("--folds", o->o.params.folds, "folds K (kfold: folds stratified by subject)")->capture_default_str();
  cmd->add_option("--seed", o->o.params.seed, "seed of the subseq draws and the kfold folds")->capture_default_str();
  add_enum_option(cmd, "--covariance", o->o.params.covariance, kCovarianceNames,
                  "pca (the paper's; the protocols' default) | model | action; query mode: model unless given (the "
                  "open-set default, docs/method.md)");
  add_enum_option(cmd, "--pca-scope", o->o.params.pca_scope, kPcaScopeNames,
                  "global (one PCA space, the paper) | fold (PCA relearnt without the tested cycles)");
  add_enum_option(cmd, "--holdout", o->o.params.holdout, kHoldoutNames,
                  "cycle (the paper: the tested cycle leaves its model) | trial (its whole trial does) | speed (the slower "
                  "trials tested against models of the faster) | xformat (second-format readings in /xformat tested, "
                  "their trial left out)");
  add_enum_option(cmd, "--method", o->o.params.method, kMethodNames,
                  "mean (the paper's mean-performance models) | lda (MMC projection of whole cycles, nearest subject "
                  "mean) | lda-nn (the same projection, nearest training cycle) | nn (nearest training cycle, PCA "
                  "metric); all but mean: full cycles only");
  add_enum_option(cmd, "--fusion", o->o.params.fusion, kFusionNames,
                  "none (one decision per test) | sum (a query trial's tests' score vectors added: one decision per "
                  "trial) | vote (the majority of its tests' names, ties to the larger sum); honest holdouts only "
                  "(trial, speed, xformat), with --compare the paper's holdout runs without; with --query and --protocol "
                  "subseq-all: each query cycle and trial named by its windows (accepted on the full-cycle statistic)");
  add_enum_option(cmd, "--fusion-unit", o->o.params.fusion_unit, kFusionUnitNames,
                  "what --fusion fuses: trial (every test of a query trial) | cycle (the windows of one test cycle: "
                  "subseq, subseq-all; any holdout)");
  add_subject_options(cmd, o->exclude, o->o.params.skip_ineligible);
  cmd->add_flag("--compare", o->compare,
                "run the protocol under the paper's holdout and every honest one (trial, speed, and xformat when "
                "the store has /xformat) and print them side by side");
  cmd->add_flag("--keep-tests,!--no-keep-tests", o->o.keep_tests,
                "store the per-test arrays (true, predicted, cycle, score, repeat, window, scores) in /identify/<key> "
                "(default; --no-keep-tests: summaries and confusion only)");
  add_sync_options(cmd, o->o.sync);
  add_model_options(cmd, o->o.model);
  cmd->add_option("--query", o->query, "trial files or directories to identify (query mode)");
  add_enum_option(cmd, "--format", o->format, kFormatNames, "query file format: " + enum_choices(kFormatNames, " | "));
  add_markers_option(cmd, o->markers, "query mode: the set of C3D queries")->capture_default_str();
  cmd->add_flag("--json", o->json, "query mode: print one JSON object");
  cmd->add_option("--reject-below", o->reject,
                  "query mode: report `unknown` below this value of the --norm statistic (overrides the threshold "
                  "`train` calibrated)");
  add_enum_option(cmd, "--norm", o->norm, kScoreNormNames,
                  "query mode: score normalisation of the open-set decision (default: the calibrated one, raw)");
  add_threads_option(cmd, o->o.threads);
  on_run(cmd, action, [o, cmd] {
    if (o->o.sync.scope != SyncScope::Subject)
      throw UsageError("identify uses per-subject models: --scope must be subject");
    o->o.params.d = o->o.model.d;  // --d: the direction window and the subsequence length
    o->o.params.exclude = parse_exclude(o->exclude);
    if (!o->query.empty()) {
      if (o->o.params.method != Method::Mean)
        throw UsageError(std::string("--method ") + method_name(o->o.params.method) +
                         " is for the protocols; --query names trials with the mean models");
      QueryOptions q;
      q.store = o->o.store;
      q.paths = o->query;
      q.format = o->format;
      q.markers = o->markers;
      q.sync = o->o.sync;
      q.model = o->o.model;
      q.params = o->o.params;
      if (!cmd->count("--covariance")) q.params.covariance = kQueryCovariance;  // the open-set default
      q.has_reject = cmd->count("--reject-below") > 0;
      q.reject_below = o->reject;
      q.threads = o->o.threads;
      if (cmd->count("--norm")) q.norm = static_cast<int>(o->norm);
      print_query(run_query(q), o->json, std::cout);
      return 0;
    }
    // The query-mode options mean nothing to the protocols: refused rather than ignored.
    for (const char* opt : {"--json", "--reject-below", "--norm", "--markers"})
      if (cmd->count(opt))
        throw UsageError(std::string(opt) + " is for query mode (--query FILES); the protocols print their tables");
    if (plan_requested())
      return print_stage_plan(*plan_identify_job(o->o, true, false, true).plan,
                              std::string("gaitflow identify ") + protocol_name(o->o.params.protocol));
    if (o->compare) {
      const std::vector<IdentifyResult> rs = run_protocol_comparison(o->o);
      const Store st = Store::open_read(o->o.store);
      for (const IdentifyResult& r : rs) {
        print_identify_result(r, std::string("identify ") + protocol_name(r.params.protocol) + ", holdout " +
                                     holdout_name(r.params.holdout), std::cout);
        if (const std::string x = xformat_breakdown(st, r); !x.empty()) std::cout << "per format: " << x << "\n";
      }
      std::cout << "\n";
      print_protocol_table(rs, std::cout);
      return 0;
    }
    const IdentifyResult r = run_identify(o->o);
    print_identify_result(r, std::string("identify ") + protocol_name(o->o.params.protocol), std::cout);
    if (r.test_cycles != "/cycles") std::cout << "per format: " << xformat_breakdown(Store::open_read(o->o.store), r) << "\n";
    std::cout << "(" << std::fixed << std::setprecision(2) << r.seconds << " s)\n";
    return 0;
  });
  add_openset_command(app, action);
}

}  // namespace gaitflow::cli
