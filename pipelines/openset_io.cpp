// The open-set result's side: `identify --query`'s motion files, the calibration it reads,
// `train`'s calibration and the printed tables (pipelines/openset.hpp).
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <filesystem>
#include <iomanip>
#include <map>
#include <ostream>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "pipelines/openset.hpp"

namespace gaitflow {

std::vector<TrialSpec> collect_motion_files(const std::vector<std::string>& paths, Format format,
                                            std::vector<std::string>& skipped, const std::string& markers) {
  namespace fs = std::filesystem;
  std::vector<TrialSpec> specs;
  for (const auto& p : paths) {
    if (!fs::is_directory(p)) {
      specs.push_back(trial_from_path(p, format));
      continue;
    }
    std::vector<fs::path> files;
    for (auto& e : fs::recursive_directory_iterator(p)) {
      if (!e.is_regular_file()) continue;
      std::string ext = e.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
      const std::string name = e.path().string();
      if (ext != ".amc" && ext != ".bvh" && ext != ".c3d") {
        if (ext != ".asf") skipped.push_back(name + ": not a motion file (.amc, .bvh or .c3d)");
        continue;
      }
      if (name.find(".daz.") != std::string::npos) {
        skipped.push_back(name + ": a Daz-rigged BVH (another skeleton than cgspeed's; not read)");
        continue;
      }
      files.push_back(e.path());
    }
    std::sort(files.begin(), files.end());
    for (const auto& f : files) specs.push_back(trial_from_path(f.string(), format));
  }
  for (auto& spec : specs) spec.markers = markers;  // read by the C3D reader alone
  std::sort(skipped.begin(), skipped.end());
  return specs;
}

Calibration read_calibration(const Store& st, const std::string& key, ScoreNorm norm, bool norm_given) {
  Calibration c;
  const std::string grp = "/openset/" + key;
  if (!st.exists(grp)) return c;
  c.norm = norm_given ? norm : parse_score_norm(st.read_attr_string(grp, "default_norm"));
  const std::string gn = grp + "/" + score_norm_name(c.norm);
  if (!st.exists(gn)) return c;
  c.found = true;
  c.cycle_threshold = st.read_attr_double(gn, "cycle_threshold");
  c.trial_threshold = st.read_attr_double(gn, "trial_threshold");
  const std::string how = st.read_attr_string(grp, "calibration");
  const std::string fm = st.read_attr_string(grp, "formats");
  for (std::size_t pos = 0; pos < fm.size();) {
    const std::size_t comma = std::min(fm.find(',', pos), fm.size());
    c.formats.push_back(fm.substr(pos, comma - pos));
    pos = comma + 1;
  }
  c.source = std::string("calibrated on the training set (") + (how == "eer" ? "at the equal error rate" : how) +
             " of trial-disjoint genuine against leave-one-subject-out impostor queries, " +
             std::to_string(st.read_attr_i64(grp, "genuine_cycles")) + " and " +
             std::to_string(st.read_attr_i64(grp, "loso_cycles")) + " cycles; /openset/" + key + ")";
  const std::string which = c.norm == ScoreNorm::GNorm ? "genuine" : "cohort";
  c.cohort.mean = st.read_f64(grp + "/" + which + "_mean").data;
  c.cohort.sd = st.read_f64(grp + "/" + which + "_sd").data;
  if (st.has_attr(grp, "cross_formats")) {
    const std::string cf = st.read_attr_string(grp, "cross_formats");
    for (std::size_t pos = 0; pos < cf.size();) {
      const std::size_t comma = std::min(cf.find(',', pos), cf.size());
      const std::string fmt = cf.substr(pos, comma - pos);
      pos = comma + 1;
      const std::string gf = gn + "/" + fmt;
      if (!st.exists(gf)) continue;
      c.cross[fmt] = {st.read_attr_double(gf, "cycle_threshold"), st.read_attr_double(gf, "trial_threshold")};
    }
  }
  return c;
}

OpensetResult calibrate_open_set(const std::string& store, const SyncParams& sync, const ModelOptions& model,
                                 double far, int threads, Covariance covariance) {
  OpensetOptions o;
  o.params.covariance = covariance;
  o.store = store;
  o.sync = sync;
  o.sync.scope = SyncScope::Subject;
  o.model = model;
  o.params.d = model.d;
  o.far = far;
  o.threads = threads;
  o.world = false;  // `openset` evaluates and stores the world norm
  try {
    return run_openset(o);
  } catch (const DataError& e) {
    OpensetResult r;
    r.calibration = std::string("not calibrated: ") + e.what();
    return r;
  }
}

void print_calibration(const OpensetResult& r, std::ostream& out) {
  for (const auto& n : r.norms)
    if (n.norm == r.default_norm) {
      out << "open-set threshold (" << score_norm_name(n.norm) << ", " << r.calibration << "): cycles "
          << std::setprecision(4) << n.cycle.threshold << " (EER " << std::fixed << std::setprecision(1)
          << 100 * n.cycle.roc_training.eer << "%), trials " << std::setprecision(4) << std::defaultfloat
          << n.trial.threshold << " (EER " << std::fixed << std::setprecision(1) << 100 * n.trial.roc_training.eer
          << "%) -> /openset/" << r.key << "\n"
          << std::defaultfloat;
      return;
    }
  out << "open-set threshold: " << r.calibration << "\n";
}

void print_openset(const OpensetResult& r, std::ostream& out) {
  const OpensetNorm& any = r.norms.front();
  out << "open set: " << r.subjects.size() << " enrolled subjects (";
  for (std::size_t k = 0; k < r.subjects.size(); ++k) out << (k ? " " : "") << subject_name(r.subjects[k]);
  out << "); genuine (trial-disjoint): " << any.cycle.genuine.size() << " cycles / " << any.trial.genuine.size()
      << " trials; impostors: leave-one-subject-out " << any.cycle.loso.size() << " cycles / " << any.trial.loso.size()
      << " trials, strangers " << any.cycle.stranger.size() << " cycles / " << any.trial.stranger.size()
      << " trials; covariance " << r.covariance
      << "\nthresholds calibrated on the training set alone (genuine vs leave-one-subject-out, "
      << r.calibration << "); EER over every impostor, strangers included\n";
  out << "norm       level       EER    EER(train)  threshold    named   LOSO unk  strangers unk   CMC 1..5"
         "             nested: named  LOSO unk\n";
  auto row = [&](const std::string& name, const std::string& label, const OpensetLevel& L, bool is_default) {
    out << std::left << std::setw(11) << name << std::setw(10) << label << std::right << std::fixed
        << std::setprecision(1) << std::setw(6) << 100 * L.roc.eer << "%" << std::setw(10) << 100 * L.roc_training.eer
        << "%" << std::setprecision(3) << std::setw(12) << L.threshold << std::setprecision(1) << std::setw(8)
        << 100 * L.genuine_named << "%" << std::setw(9) << 100 * L.loso_rejected << "%" << std::setw(13);
    if (L.stranger.empty()) out << "-" << " ";
    else out << 100 * L.stranger_rejected << "%";
    out << "  ";
    std::ostringstream cmc;
    for (double c : L.cmc) cmc << " " << std::fixed << std::setprecision(1) << 100 * c;
    out << std::left << std::setw(26) << cmc.str() << std::right;
    if (L.nested.valid)
      out << std::setw(13) << 100 * L.nested.genuine_named << "%" << std::setw(9) << 100 * L.nested.impostor_rejected
          << "%";
    else out << std::setw(14) << "-" << std::setw(10) << "-";
    out << (is_default ? "   (default)" : "") << "\n";
  };
  for (const auto& n : r.norms) {
    row(score_norm_name(n.norm), "cycle", n.cycle, n.norm == r.default_norm);
    row(score_norm_name(n.norm), "trial", n.trial, false);
    for (const auto& [fmt, L] : n.cycle_by_format) {
      row(score_norm_name(n.norm), fmt + " cycle", L, false);
      row(score_norm_name(n.norm), fmt + " trial", n.trial_by_format.at(fmt), false);
    }
  }
  for (const auto& w : r.windows) {
    row(window_stat_name(w.stat), "cycle", w.cycle, false);
    row(window_stat_name(w.stat), "trial", w.trial, false);
  }
  out << std::defaultfloat;
  if (!r.skipped.empty()) {
    out << "skipped:\n";
    for (const auto& s : r.skipped) out << "  " << s << "\n";
  }
  out << "(" << std::setprecision(2) << r.seconds << " s)\n";
}

namespace {

double median_of(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}

int subject_of_id(const std::string& id) {  // "SS_TT ..." (a query's trial id first)
  const std::size_t u = id.find('_');
  return u == std::string::npos ? 0 : std::atoi(id.substr(0, u).c_str());
}

}  // namespace

void print_openset_subjects(const OpensetResult& r, ScoreNorm norm, std::ostream& out) {
  const OpensetNorm* n = nullptr;
  for (const auto& x : r.norms)
    if (x.norm == norm) n = &x;
  if (!n) return;
  for (const auto& [label, L] : {std::pair<const char*, const OpensetLevel*>{"cycle", &n->cycle}, {"trial", &n->trial}}) {
    out << "\nper subject, " << score_norm_name(norm) << ", " << label << " level (threshold " << std::fixed
        << std::setprecision(3) << L->threshold << "): genuine (trial-disjoint) and leave-one-subject-out queries\n"
        << "subject  genuine  median   rejected  wrong-named    loso   median   accepted\n";
    std::map<int, std::vector<double>> gen, imp;
    std::map<int, int> rejected, wrong, accepted;
    for (std::size_t i = 0; i < L->genuine.size(); ++i) {
      const int s = subject_of_id(L->genuine_id[i]);
      gen[s].push_back(L->genuine[i]);
      rejected[s] += L->genuine[i] < L->threshold;
      wrong[s] += !L->genuine_correct[i];
    }
    for (std::size_t i = 0; i < L->loso.size(); ++i) {
      const int s = subject_of_id(L->loso_id[i]);
      imp[s].push_back(L->loso[i]);
      accepted[s] += L->loso[i] >= L->threshold;
    }
    for (int s : r.subjects) {
      const auto& g = gen[s];
      const auto& im = imp[s];
      char buf[256];
      std::snprintf(buf, sizeof buf, "%7s %8zu %8.1f %10d %12d %7zu %8.1f %10d\n", subject_name(s).c_str(), g.size(),
                    median_of(g), rejected[s], wrong[s], im.size(), median_of(im), accepted[s]);
      out << buf;
    }
  }
}

}  // namespace gaitflow
