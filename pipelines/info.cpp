#include "pipelines/info.hpp"

#include <iomanip>
#include <map>

#include "engine/store.hpp"

namespace gaitflow {

void print_store_info(const std::string& path, std::ostream& out) {
  const Store s = Store::open_read(path);
  out << path << ": " << s.read_attr_string("/", "schema") << " schema_version "
      << s.read_attr_i64("/", "schema_version") << ", produced by " << s.read_attr_string("/", "producer")
      << "\n";
  if (!s.exists("/cycles")) {
    out << "  (no ingested cycles)\n";
    return;
  }
  const auto trials = s.list("/trials");
  const auto subj = s.read_i32("/cycles/subject").data;
  const auto start = s.read_i64("/cycles/start").data;
  const auto stop = s.read_i64("/cycles/stop").data;
  const auto d_trial = s.read_strings("/cycles/discarded/trial");
  const auto d_reason = s.read_strings("/cycles/discarded/reason");
  struct Row {
    int trials = 0, kept = 0;
    long long frames = 0;
    std::map<std::string, int> discarded;
  };
  std::map<int, Row> rows;
  for (const auto& t : trials) rows[static_cast<int>(s.read_attr_i64("/trials/" + t, "subject"))].trials++;
  for (std::size_t i = 0; i < subj.size(); ++i) {
    rows[subj[i]].kept++;
    rows[subj[i]].frames += stop[i] - start[i];
  }
  for (std::size_t i = 0; i < d_trial.size(); ++i) {
    std::string reason = d_reason[i];
    if (auto p = reason.find(" ("); p != std::string::npos) reason = reason.substr(0, p);
    rows[std::stoi(d_trial[i].substr(0, d_trial[i].find('_')))].discarded[reason]++;
  }
  out << "  postures: frame " << s.read_attr_string("/postures", "frame") << ", "
      << s.shape("/postures/data")[0] << " rows\n";
  out << "  subject  trials  kept  postures  mean_len  discarded\n";
  int tt = 0, tk = 0;
  long long tf = 0;
  for (const auto& [sub, r] : rows) {
    out << "  " << std::setw(7) << std::setfill('0') << std::setw(2) << sub << std::setfill(' ')
        << std::setw(13) << r.trials << std::setw(6) << r.kept << std::setw(10) << r.frames << std::setw(10)
        << std::fixed << std::setprecision(1) << (r.kept ? double(r.frames) / r.kept : 0.0) << "  ";
    bool first = true;
    for (const auto& [why, n] : r.discarded) {
      out << (first ? "" : "; ") << n << " " << why;
      first = false;
    }
    out << "\n";
    tt += r.trials;
    tk += r.kept;
    tf += r.frames;
  }
  out << "  total   " << std::setw(8) << tt << std::setw(6) << tk << std::setw(10) << tf << std::setw(10)
      << std::fixed << std::setprecision(1) << (tk ? double(tf) / tk : 0.0) << "\n";
  for (const char* group : {"sync", "models", "analysis", "identify", "sweeps"})
    if (s.exists(std::string("/") + group))
      for (const auto& k : s.list(std::string("/") + group)) out << "  /" << group << "/" << k << "\n";
}

}  // namespace gaitflow
