#include "pipelines/report_text.hpp"

#include <algorithm>

#include <cstdio>

#include "pipelines/naming.hpp"

namespace gaitflow {

namespace {

void print_confusion(const IdentifyResult& r, const RowMatrix& confusion, std::ostream& out, bool markdown) {
  char buf[64];
  const std::size_t S = r.subjects.size();
  out << (markdown ? "| true \\ predicted |" : "true\\pred");
  for (auto s : r.subjects) {
    std::snprintf(buf, sizeof buf, markdown ? " %02d |" : " %5.2d", s);
    out << buf;
  }
  out << (markdown ? " accuracy |\n" : "   acc\n");
  if (markdown) {
    out << "|---|";
    for (std::size_t k = 0; k <= S; ++k) out << "---|";
    out << "\n";
  }
  for (std::size_t i = 0; i < S; ++i) {
    std::snprintf(buf, sizeof buf, markdown ? "| %02d |" : "%9.2d", r.subjects[i]);
    out << buf;
    for (std::size_t j = 0; j < S; ++j) {
      const double v = confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
      if (markdown) std::snprintf(buf, sizeof buf, v == 0 ? " |" : v < 9.95 ? " %.1f |" : " %.0f |", v);
      else std::snprintf(buf, sizeof buf, v == 0 ? "     ." : " %5.1f", v);
      out << buf;
    }
    const bool untested = std::find(r.not_testable.begin(), r.not_testable.end(), r.subjects[i]) != r.not_testable.end();
    if (untested) std::snprintf(buf, sizeof buf, markdown ? " not testable |" : "   n/t");
    else
      std::snprintf(buf, sizeof buf, markdown ? " %.1f%% |" : " %5.1f%%",
                    confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i)));
    out << buf << "\n";
  }
}

}  // namespace

void print_identify_result(const IdentifyResult& r, const std::string& title, std::ostream& out, bool markdown) {
  char buf[96];
  out << (markdown ? "#### " : "") << title << "\n";
  if (markdown) out << "\n";
  // The result by its parameters; the store key only as its id.
  out << (markdown ? "Result `" : "result ") << result_name(r) << (markdown ? "`, id `/identify/" : ", id /identify/")
      << r.key << (markdown ? "`.\n\n" : "\n");
  print_confusion(r, r.confusion, out, markdown);
  std::snprintf(buf, sizeof buf, "%.1f%%", 100 * r.accuracy);
  out << (markdown ? "\n" : "") << "overall accuracy " << buf;
  std::snprintf(buf, sizeof buf, "%.1f%%", 100 * r.mean_class_accuracy);
  out << ", mean per-subject accuracy " << buf << " (" << r.test_count() << " tests"
      << (r.not_testable.empty() ? "" : ", mean over the tested subjects") << ")\n";
  if (!r.not_testable.empty()) {
    out << (markdown ? "\n" : "") << "not testable (candidates only, never tested):";
    for (std::size_t i = 0; i < r.not_testable.size(); ++i) {
      std::snprintf(buf, sizeof buf, " %02d", r.not_testable[i]);
      out << (i ? ";" : "") << buf << " (" << (i < r.not_testable_reason.size() ? r.not_testable_reason[i] : "?") << ")";
    }
    out << "\n";
  }
  if (r.test_cycles != "/cycles") out << "test cycles: the second-format readings in " << r.test_cycles << "\n";
  if (r.params.fusion != Fusion::None) {  // one decision per query trial
    const bool per_cycle = r.params.fusion_unit == FusionUnit::Cycle;
    const char* unit = per_cycle ? "cycle" : "trial";
    out << (markdown ? "\n" : "") << "fused over each " << (per_cycle ? "test cycle's windows" : "trial's tests")
        << " (--fusion " << fusion_name(r.params.fusion) << "), one decision per " << unit
        << (r.params.protocol == Protocol::Subseq && !per_cycle ? " and repetition" : "") << ":\n"
        << (markdown ? "\n" : "");
    print_confusion(r, r.trial_confusion, out, markdown);
    std::snprintf(buf, sizeof buf, "%.1f%%", 100 * r.trial_accuracy);
    out << (markdown ? "\n" : "") << unit << " accuracy " << buf;
    std::snprintf(buf, sizeof buf, "%.1f%%", 100 * r.trial_mean_class_accuracy);
    out << ", mean per-subject " << unit << " accuracy " << buf << " (" << r.trials.size() << " " << unit << "s)\n";
    if (!markdown) {
      out << (per_cycle ? "cycle         " : "trial         ") << " true  predicted  tests\n";
      for (const TrialOutcome& t : r.trials) {
        std::string id = t.trial;
        if (r.params.protocol == Protocol::Subseq) id += " r" + std::to_string(t.repeat);
        std::snprintf(buf, sizeof buf, "%-14s %4.2d %10.2d %6d%s\n", id.c_str(), t.true_subject, t.predicted, t.tests,
                      t.true_subject == t.predicted ? "" : "  wrong");
        out << buf;
      }
    }
  }
  if (markdown) out << "\n";
}

}  // namespace gaitflow
