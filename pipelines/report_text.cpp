#include "pipelines/report_text.hpp"

#include <algorithm>

#include <cstdio>

#include "pipelines/naming.hpp"

namespace gaitflow {

void print_identify_result(const IdentifyResult& r, const std::string& title, std::ostream& out, bool markdown) {
  char buf[64];
  const std::size_t S = r.subjects.size();
  out << (markdown ? "#### " : "") << title << "\n";
  if (markdown) out << "\n";
  // The result by its parameters; the store key only as its id.
  out << (markdown ? "Result `" : "result ") << result_name(r) << (markdown ? "`, id `/identify/" : ", id /identify/")
      << r.key << (markdown ? "`.\n\n" : "\n");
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
      const double v = r.confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
      if (markdown) std::snprintf(buf, sizeof buf, v == 0 ? " |" : v < 9.95 ? " %.1f |" : " %.0f |", v);
      else std::snprintf(buf, sizeof buf, v == 0 ? "     ." : " %5.1f", v);
      out << buf;
    }
    const bool untested = std::find(r.not_testable.begin(), r.not_testable.end(), r.subjects[i]) != r.not_testable.end();
    if (untested) std::snprintf(buf, sizeof buf, markdown ? " not testable |" : "   n/t");
    else
      std::snprintf(buf, sizeof buf, markdown ? " %.1f%% |" : " %5.1f%%",
                    r.confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i)));
    out << buf << "\n";
  }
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
  if (markdown) out << "\n";
}

}  // namespace gaitflow
