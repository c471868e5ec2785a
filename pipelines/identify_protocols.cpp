// The honest identification protocols (issue 17; method.md §10 "Honest protocols"): their plans
// (gallery, testable subjects, the speed split, the cross-format test cycles), /xformat, and the
// side-by-side table. The units themselves run in identify_units.cpp like the paper's.
#include "pipelines/identify_protocols.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <set>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "nodes/format_calibration.hpp"
#include "pipelines/gait_store.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

XformatCycles read_xformat(const Store& st) {
  XformatCycles x;
  if (!st.is_group("/xformat")) return x;
  x.trial = st.read_strings("/xformat/trial");
  x.format = st.read_strings("/xformat/format");
  x.source = st.read_strings("/xformat/source");
  x.subject = st.read_i32("/xformat/subject").data;
  x.index = st.read_i32("/xformat/index").data;
  x.start = st.read_i64("/xformat/start").data;
  x.stop = st.read_i64("/xformat/stop").data;
  const auto offset = st.read_i64("/xformat/offset").data;
  const RowMatrix all = st.read_matrix("/xformat/postures");
  const std::size_t C = x.trial.size();
  if (x.format.size() != C || x.source.size() != C || x.subject.size() != C || x.index.size() != C ||
      x.start.size() != C || x.stop.size() != C || offset.size() != C + 1 ||
      (C && offset.back() != static_cast<std::int64_t>(all.rows())))
    throw StoreError(st.path() + ": the datasets of /xformat differ in length (damaged store?)");
  for (std::size_t c = 0; c < C; ++c) {
    const auto a = offset[c], b = offset[c + 1];
    if (a < 0 || b <= a || b > all.rows()) throw StoreError(st.path() + ": /xformat/offset is not ascending");
    x.postures.push_back(all.middleRows(static_cast<Eigen::Index>(a), static_cast<Eigen::Index>(b - a)));
    x.row.push_back(static_cast<std::int64_t>(c));
  }
  if (st.has_attr("/xformat", "skipped")) {
    const std::string s = st.read_attr_string("/xformat", "skipped");
    for (std::size_t pos = 0; pos < s.size();) {
      const std::size_t semi = std::min(s.find("; ", pos), s.size());
      x.skipped.push_back(s.substr(pos, semi - pos));
      pos = semi + 2;
    }
  }
  return x;
}

std::map<std::string, double> trial_speeds(const Store& st) {
  // Only the strides' speed column (read_trial_gaits() reads all ten and the sides: a tenth of the
  // reads; this runs three times per `paper`, on the planning's serial path).
  std::map<std::string, double> out;
  if (!st.exists("/trials")) return out;
  for (const std::string& t : st.list("/trials")) {
    const std::string g = "/trials/" + t + "/gait/strides/", d = g + kGaitParameters[gp::Speed].name;
    if (!st.exists(g + "side") || !st.exists(d)) continue;
    if (st.shape(d) != st.shape(g + "side"))
      throw StoreError(st.path() + ": " + d + " does not match its strides");
    std::vector<double> v;
    for (double x : st.read_f64(d).data)
      if (std::isfinite(x)) v.push_back(x);
    if (v.empty()) continue;
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    out[t] = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  }
  return out;
}

void plan_honest_protocol(const Store& in, const IdentifyOptions& opt, IdentifyPlan& plan) {
  const Holdout h = opt.params.holdout;
  const auto subject = in.read_i32("/cycles/subject").data;
  const auto trial = in.read_strings("/cycles/trial");
  std::map<int, std::set<std::string>> trials_of;  // trials with >= 1 kept cycle
  for (std::size_t i = 0; i < subject.size(); ++i) trials_of[subject[i]].insert(trial[i]);
  std::map<std::string, double> speed;
  if (h == Holdout::Speed) speed = trial_speeds(in);
  std::shared_ptr<XformatCycles> xf;
  std::map<int, std::size_t> xf_count;  // second-format cycles per subject whose trial is in /cycles
  if (h == Holdout::Xformat) {
    if (!in.is_group("/xformat"))
      throw DataError(in.path() + ": --holdout xformat needs second-format test cycles in /xformat: run "
                      "`gaitflow ingest-xformat --store " + in.path() + " --data DIR` first");
    xf = std::make_shared<XformatCycles>(read_xformat(in));
  }
  if (h == Holdout::Xformat && opt.params.pca_scope != PcaScope::Global)
    throw UsageError("--holdout xformat needs --pca-scope global (its test cycles are projected with the store's Ω)");
  if ((h == Holdout::Speed || h == Holdout::Xformat) && opt.params.protocol == Protocol::KFold)
    throw UsageError(std::string("--protocol kfold does not combine with --holdout ") + holdout_name(h) +
                     " (its test set is fixed)");
  std::string rejected;  // for the error when nothing is testable
  for (const auto& [s, trials] : trials_of) {
    if (std::find(opt.params.exclude.begin(), opt.params.exclude.end(), s) != opt.params.exclude.end()) continue;
    std::string why;
    if (trials.size() < 2) why = "a single trial (" + *trials.begin() + ")";
    if (why.empty() && h == Holdout::Speed) {
      std::vector<std::pair<double, std::string>> known;
      std::string unknown;
      for (const auto& t : trials) {
        const auto it = speed.find(t);
        if (it != speed.end()) known.push_back({it->second, t});
        else unknown += (unknown.empty() ? "" : ",") + t;
      }
      if (known.size() < 2) why = "no walking speed for trial(s) " + unknown;
      else {
        // Faster first (ties by trial id); the slower floor(n/2) trials are tested.
        std::sort(known.begin(), known.end(), [](const auto& a, const auto& b) {
          return a.first != b.first ? a.first > b.first : a.second < b.second;
        });
        for (std::size_t k = (known.size() + 1) / 2; k < known.size(); ++k) plan.test_trials.insert(known[k].second);
      }
    }
    if (why.empty() && h == Holdout::Xformat) {
      std::size_t n = 0;
      for (std::size_t c = 0; c < xf->trial.size(); ++c) n += xf->subject[c] == s && trials.count(xf->trial[c]);
      if (!n) why = "no second-format reading of its trials";
      xf_count[s] = n;
    }
    if (why.empty()) {
      plan.eligible.push_back(s);
      plan.gallery.push_back(s);
      continue;
    }
    plan.not_testable.push_back(s);
    plan.not_testable_reason.push_back(why);
    rejected += (rejected.empty() ? "" : "; ") + subject_name(s) + ": " + why;
    if (!opt.params.skip_ineligible) plan.gallery.push_back(s);  // a candidate, never tested
  }
  std::sort(plan.gallery.begin(), plan.gallery.end());
  if (h == Holdout::Xformat) {  // keep the test cycles of tested subjects whose trial is in /cycles
    auto kept = std::make_shared<XformatCycles>();
    kept->skipped = xf->skipped;
    for (std::size_t c = 0; c < xf->trial.size(); ++c) {
      if (!std::binary_search(plan.eligible.begin(), plan.eligible.end(), xf->subject[c])) continue;
      if (!trials_of[xf->subject[c]].count(xf->trial[c])) continue;
      kept->trial.push_back(xf->trial[c]);
      kept->format.push_back(xf->format[c]);
      kept->source.push_back(xf->source[c]);
      kept->subject.push_back(xf->subject[c]);
      kept->index.push_back(xf->index[c]);
      kept->start.push_back(xf->start[c]);
      kept->stop.push_back(xf->stop[c]);
      kept->postures.push_back(xf->postures[c]);
      kept->row.push_back(xf->row[c]);
    }
    plan.xformat = kept;
  }
  const std::size_t need = opt.params.skip_ineligible ? 2 : 1;
  if (plan.eligible.size() < need || plan.gallery.size() < 2)
    throw DataError(std::string("--holdout ") + holdout_name(h) + " can test " + std::to_string(plan.eligible.size()) +
                    " subject(s) of a gallery of " + std::to_string(plan.gallery.size()) +
                    " (needs >= 1 tested, >= 2 candidates)" + (rejected.empty() ? "" : "; not testable: " + rejected));
}

std::vector<Holdout> comparison_holdouts(const Store& st) {
  std::vector<Holdout> h{Holdout::Cycle, Holdout::Trial, Holdout::Speed};
  if (st.is_group("/xformat")) h.push_back(Holdout::Xformat);
  return h;
}

std::vector<IdentifyResult> run_protocol_comparison(const IdentifyOptions& opt) {
  std::vector<Holdout> holdouts;
  {
    const Store in = Store::open_read(opt.store);
    holdouts = comparison_holdouts(in);
  }
  std::vector<IdentifyResult> out;
  for (Holdout h : holdouts) {
    IdentifyOptions o = opt;
    o.params.holdout = h;
    if (!honest_holdout(h) && o.params.fusion_unit == FusionUnit::Trial)
      o.params.fusion = Fusion::None;  // a trial's other cycles are in the models
    out.push_back(run_identify(o));
  }
  return out;
}

// --- /xformat ------------------------------------------------------------------------------

XformatIngestSummary run_ingest_xformat(const XformatIngestOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  CycleChoice cycles;
  std::vector<std::string> ids = opt.trials;
  std::map<std::string, int> subject_of;
  {
    const Store in = Store::open_read(opt.store);
    if (!in.is_group("/cycles")) throw DataError(opt.store + ": no /cycles (run gaitflow ingest first)");
    if (in.has_attr("/postures", "frame") && in.read_attr_string("/postures", "frame") != "heading")
      throw DataError(opt.store + ": the postures are in the " + in.read_attr_string("/postures", "frame") +
                      " frame; ingest-xformat reads second-format trials in the heading frame only");
    if (in.has_attr("/cycles", "rule"))
      cycles.rule = parse_enum(kCycleRuleNames, in.read_attr_string("/cycles", "rule"), "/cycles rule");
    if (in.has_attr("/cycles", "foot"))
      cycles.foot = parse_enum(kFootNames, in.read_attr_string("/cycles", "foot"), "/cycles foot");
    const auto trials = in.list("/trials");
    if (ids.empty()) ids = trials;
    for (const auto& t : trials) subject_of[t] = static_cast<int>(in.read_attr_i64("/trials/" + t, "subject"));
    for (const auto& id : ids)
      if (!subject_of.count(id))
        throw UsageError("ingest-xformat: trial " + id + " is not in " + opt.store +
                         " (its AMC reading is the training data the second format is tested against)");
  }
  struct Job {
    TrialSpec spec;
    TrialResult result;
    std::string error;
  };
  std::vector<Job> jobs;
  XformatIngestSummary sum;
  std::optional<FormatCalibration> calibration;
  if (!opt.format_calibration.empty()) {
    calibration = read_format_calibration(opt.format_calibration);
    if (calibration->format != "c3d")
      throw UsageError(opt.format_calibration + ": a calibration of " + calibration->format + " readings (c3d only)");
  }
  for (const auto& id : ids)
    for (Format f : opt.formats) {
      if (f == Format::Amc || f == Format::Auto) throw UsageError("ingest-xformat: --formats takes bvh, c3d");
      const auto spec = find_trial(id, opt.data_dir, f);
      if (!spec) {
        sum.skipped.push_back(id + " " + format_name(f) + ": no file");
        continue;
      }
      jobs.push_back({*spec, {}, ""});
      if (f == Format::C3d) jobs.back().spec.markers = opt.markers;
      if (f == Format::C3d && calibration)  // refuses, before any work, offsets learned from this subject only
        (void)offsets_for(*calibration, id.substr(0, id.find('_')), opt.format_calibration);
    }
  run_in_arena(opt.threads, [&] {
    graph_for_each(jobs.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t k) {
      try {
        if (calibration && jobs[k].spec.format == Format::C3d) {
          TrialResult& r = jobs[k].result;
          r.spec = jobs[k].spec;
          r.joints = load_joints(r.spec);
          const std::string& id = r.spec.id;
          apply_joint_offsets(r.joints, offsets_for(*calibration, id.substr(0, id.find('_')), opt.format_calibration));
          split_cycles(r, PostureFrame::Heading, cycles);
        } else {
          jobs[k].result = process_trial(jobs[k].spec, PostureFrame::Heading, cycles);
        }
      } catch (const InputError& e) {
        jobs[k].error = e.what();
      }
    });
  });
  std::vector<std::string> trial, format, source;
  std::vector<std::int32_t> subject, index;
  std::vector<std::int64_t> start, stop, offset{0};
  std::vector<const RowMatrix*> parts;
  Eigen::Index rows = 0;
  for (const Job& j : jobs) {
    const std::string fmt = format_name(j.spec.format);
    if (!j.error.empty()) {
      sum.skipped.push_back(j.spec.id + " " + fmt + ": " + j.error);
      continue;
    }
    if (j.result.cycles.empty()) {
      sum.skipped.push_back(j.spec.id + " " + fmt + ": no cycle kept");
      continue;
    }
    ++sum.readings;
    for (std::size_t c = 0; c < j.result.cycles.size(); ++c) {
      trial.push_back(j.spec.id);
      format.push_back(fmt);
      source.push_back(j.spec.path);
      subject.push_back(subject_of.at(j.spec.id));
      index.push_back(static_cast<std::int32_t>(c));
      start.push_back(j.result.cycles[c].start);
      stop.push_back(j.result.cycles[c].stop);
      parts.push_back(&j.result.postures[c]);
      rows += j.result.postures[c].rows();
      offset.push_back(rows);
    }
  }
  sum.cycles = trial.size();
  if (!sum.cycles) throw DataError("ingest-xformat: no second-format cycle found for the store's trials under " +
                                   opt.data_dir);
  RowMatrix all(rows, kLimbs * 3);
  Eigen::Index at = 0;
  for (const RowMatrix* p : parts) {
    all.middleRows(at, p->rows()) = *p;
    at += p->rows();
  }
  StoreWriter w(opt.store, producer_string());
  if (w.exists("/xformat")) w.remove("/xformat");
  w.create_group("/xformat");
  w.set_attr("/xformat", "description",
             "second-format readings (cgspeed BVH, C3D) of the store's trials: test cycles of identify --holdout "
             "xformat, never used for training (method.md §10)");
  w.set_attr("/xformat", "data_dir", opt.data_dir);
  w.set_attr("/xformat", "c3d_markers", opt.markers.empty() ? std::string("detected (SPEC)") : opt.markers);
  w.set_attr("/xformat", "format_calibration", opt.format_calibration);
  std::string skipped;
  for (const auto& s : sum.skipped) skipped += (skipped.empty() ? "" : "; ") + s;
  w.set_attr("/xformat", "skipped", skipped);
  w.write("/xformat/trial", trial);
  w.write("/xformat/format", format);
  w.write("/xformat/source", source);
  w.write("/xformat/subject", subject);
  w.write("/xformat/index", index);
  w.write("/xformat/start", start);
  w.write("/xformat/stop", stop);
  w.write("/xformat/offset", offset);
  w.write("/xformat/postures", all);
  w.commit();
  return sum;
}

std::string xformat_breakdown(const Store& st, const IdentifyResult& r) {
  if (r.test_cycles != "/xformat") return "";
  const XformatCycles x = read_xformat(st);
  struct Tally {
    std::size_t tests = 0, correct = 0;
    std::map<std::string, std::map<int, std::size_t>> votes;  // reading -> predicted -> tests
    std::map<std::string, int> truth;
  };
  std::map<std::string, Tally> by;
  for (const TestOutcome& t : r.tests) {
    const auto c = static_cast<std::size_t>(t.cycle);
    if (c >= x.trial.size()) throw StoreError(st.path() + ": /identify/" + r.key + " tests a cycle /xformat lacks");
    Tally& f = by[x.format[c]];
    ++f.tests;
    f.correct += t.predicted == t.true_subject;
    f.votes[x.trial[c]][t.predicted]++;
    f.truth[x.trial[c]] = t.true_subject;
  }
  std::string out;
  char buf[256];
  for (const auto& [fmt, f] : by) {
    std::size_t right = 0;
    for (const auto& [reading, v] : f.votes) {
      int best = -1;
      std::size_t n = 0;
      for (const auto& [s, k] : v)
        if (k > n) {
          n = k;
          best = s;
        }
      right += best == f.truth.at(reading);
    }
    std::snprintf(buf, sizeof buf, "%s%s: %zu/%zu tests (%.1f%%), %zu/%zu readings (%.1f%%)", out.empty() ? "" : "; ",
                  fmt.c_str(), f.correct, f.tests, 100.0 * static_cast<double>(f.correct) / static_cast<double>(f.tests),
                  right, f.votes.size(), 100.0 * static_cast<double>(right) / static_cast<double>(f.votes.size()));
    out += buf;
  }
  if (!r.trials.empty()) {  // --fusion: the fused decisions per format (ids "SS_TT:fmt", "SS_TT:fmt@row")
    std::map<std::string, std::pair<std::size_t, std::size_t>> fused;  // format -> (correct, decisions)
    for (const TrialOutcome& t : r.trials) {
      const std::size_t colon = t.trial.find(':');
      std::string fmt = colon == std::string::npos ? "?" : t.trial.substr(colon + 1);
      fmt = fmt.substr(0, fmt.find('@'));
      fused[fmt].first += t.predicted == t.true_subject;
      ++fused[fmt].second;
    }
    out += std::string("; fused (") + fusion_name(r.params.fusion) + " per " +
           fusion_unit_name(r.params.fusion_unit) + "):";
    for (const auto& [fmt, n] : fused) {
      std::snprintf(buf, sizeof buf, " %s %zu/%zu (%.1f%%)", fmt.c_str(), n.first, n.second,
                    100.0 * static_cast<double>(n.first) / static_cast<double>(n.second));
      out += buf;
    }
  }
  return out;
}

// --- the table -----------------------------------------------------------------------------

void print_protocol_table(const std::vector<IdentifyResult>& results, std::ostream& out, bool markdown) {
  char buf[512];
  auto label = [](const IdentifyResult& r) {
    switch (r.params.holdout) {
      case Holdout::Cycle: return "paper (cycle held out)";
      case Holdout::Trial: return "trial-disjoint";
      case Holdout::Speed: return "speed-stratified";
      case Holdout::Xformat: return "cross-format trial-disjoint";
    }
    return "?";
  };
  bool fused = false;  // a trial-level column pair when any row fused its trials
  for (const IdentifyResult& r : results) fused = fused || r.params.fusion != Fusion::None;
  auto trial_cells = [&](const IdentifyResult& r) {
    if (!fused) return std::string();
    char cell[128];
    if (r.params.fusion == Fusion::None) return std::string(markdown ? " – | – |" : "      –                   –           –");
    const std::string how =
        std::string(fusion_name(r.params.fusion)) + (r.params.fusion_unit == FusionUnit::Cycle ? " per cycle" : "");
    std::snprintf(cell, sizeof cell, markdown ? " %zu, %s: %.1f%% | %.1f%% |" : " %5zu %-14s %6.1f%% %10.1f%%",
                  r.trials.size(), how.c_str(), 100 * r.trial_accuracy, 100 * r.trial_mean_class_accuracy);
    return std::string(cell);
  };
  if (markdown)
    out << "| protocol | holdout | tests | subjects tested / gallery | accuracy | mean per subject |"
        << (fused ? " trials, fusion: accuracy | trials, per subject |" : "") << " not testable |\n"
        << "|---|---|---|---|---|---|" << (fused ? "---|---|" : "") << "---|\n";
  else
    out << "protocol                     identify     holdout   tests  tested/gallery  accuracy  per subject"
        << (fused ? "  fused fusion         accuracy per subject" : "") << "\n";
  for (const IdentifyResult& r : results) {
    std::string nt;
    for (std::size_t i = 0; i < r.not_testable.size(); ++i)
      nt += (nt.empty() ? "" : "; ") + subject_name(r.not_testable[i]) + " (" +
            (i < r.not_testable_reason.size() ? r.not_testable_reason[i] : std::string("?")) + ")";
    std::size_t tested = 0;
    for (int sub : r.subjects)
      tested += std::find(r.not_testable.begin(), r.not_testable.end(), sub) == r.not_testable.end();
    if (markdown) {
      std::snprintf(buf, sizeof buf, "| %s, %s | %s | %zu | %zu / %zu | %.1f%% | %.1f%% |%s %s |\n", label(r),
                    protocol_name(r.params.protocol), holdout_name(r.params.holdout), r.test_count(), tested,
                    r.subjects.size(), 100 * r.accuracy, 100 * r.mean_class_accuracy, trial_cells(r).c_str(),
                    nt.empty() ? "–" : nt.c_str());
      out << buf;
    } else {
      std::snprintf(buf, sizeof buf, "%-28s %-12s %-8s %6zu  %6zu/%-7zu %8.1f%% %10.1f%%%s\n", label(r),
                    protocol_name(r.params.protocol), holdout_name(r.params.holdout), r.test_count(), tested,
                    r.subjects.size(), 100 * r.accuracy, 100 * r.mean_class_accuracy, trial_cells(r).c_str());
      out << buf;
      if (!nt.empty()) out << "    not testable: " << nt << "\n";
    }
  }
}

}  // namespace gaitflow
