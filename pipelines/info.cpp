#include "pipelines/info.hpp"

#include <cstdio>
#include <iomanip>

#include "engine/store.hpp"

namespace gaitflow {

std::map<int, SubjectSummary> summarize_subjects(const Store& s) {
  std::map<int, SubjectSummary> rows;
  const auto trials = s.list("/trials");
  const auto subj = s.read_i32("/cycles/subject").data;
  const auto start = s.read_i64("/cycles/start").data;
  const auto stop = s.read_i64("/cycles/stop").data;
  const auto d_trial = s.read_strings("/cycles/discarded/trial");
  const auto d_reason = s.read_strings("/cycles/discarded/reason");
  for (const auto& t : trials) rows[static_cast<int>(s.read_attr_i64("/trials/" + t, "subject"))].trials++;
  for (std::size_t i = 0; i < subj.size(); ++i) {
    rows[subj[i]].kept++;
    rows[subj[i]].postures += stop[i] - start[i];
  }
  for (std::size_t i = 0; i < d_trial.size(); ++i) {
    std::string reason = d_reason[i];
    if (auto p = reason.find(" ("); p != std::string::npos) reason = reason.substr(0, p);
    rows[static_cast<int>(s.read_attr_i64("/trials/" + d_trial[i], "subject"))].discarded[reason]++;
  }
  return rows;
}

void print_subject_table(const std::map<int, SubjectSummary>& rows, std::ostream& out, bool markdown) {
  char buf[160];
  if (markdown)
    out << "| subject | trials | cycles kept | postures | mean cycle length (frames) | discarded (why) |\n"
           "|---|---|---|---|---|---|\n";
  else out << "  subject  trials  kept  postures  mean_len  discarded\n";
  SubjectSummary total;
  for (const auto& [sub, r] : rows) {
    std::string why;
    for (const auto& [reason, n] : r.discarded) why += (why.empty() ? "" : "; ") + std::to_string(n) + " " + reason;
    std::snprintf(buf, sizeof buf, markdown ? "| %02d | %d | %d | %lld | %.1f | " : "  %02d %13d %5d %9lld %9.1f  ",
                  sub, r.trials, r.kept, r.postures, r.mean_length());
    out << buf << why << (markdown ? " |\n" : "\n");
    total.trials += r.trials;
    total.kept += r.kept;
    total.postures += r.postures;
    for (const auto& [reason, n] : r.discarded) total.discarded[reason] += n;
  }
  std::string why;
  for (const auto& [reason, n] : total.discarded) why += (why.empty() ? "" : "; ") + std::to_string(n) + " " + reason;
  std::snprintf(buf, sizeof buf, markdown ? "| all | %d | %d | %lld | %.1f | " : "  all %12d %5d %9lld %9.1f  ",
                total.trials, total.kept, total.postures, total.mean_length());
  out << buf << why << (markdown ? " |\n" : "\n");
}

void print_store_info(const std::string& path, std::ostream& out) {
  const Store s = Store::open_read(path);
  out << path << ": " << s.read_attr_string("/", "schema") << " schema_version "
      << s.read_attr_i64("/", "schema_version") << ", produced by " << s.read_attr_string("/", "producer") << "\n";
  if (!s.ingest_id().empty()) out << "  ingest_id " << s.ingest_id() << "\n";
  if (!s.exists("/cycles")) {
    out << "  (no ingested cycles)\n";
    return;
  }
  out << "  postures: frame " << s.read_attr_string("/postures", "frame") << ", " << s.shape("/postures/data")[0]
      << " rows\n";
  print_subject_table(summarize_subjects(s), out, false);
  // Every result group, flagged when it was not computed from the cycles the store holds now.
  if (s.is_group("/pca"))
    if (const std::string why = s.stale_reason("/pca"); !why.empty()) out << "  /pca  [" << why << "]\n";
  for (const char* group : {"sync", "models", "analysis", "identify", "sweeps"})
    if (s.exists(std::string("/") + group))
      for (const auto& k : s.list(std::string("/") + group)) {
        const std::string g = std::string("/") + group + "/" + k;
        const std::string why = s.stale_reason(g);
        out << "  " << g << (why.empty() ? "" : "  [" + why + "]") << "\n";
      }
}

}  // namespace gaitflow
