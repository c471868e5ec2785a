#include "pipelines/info.hpp"

#include <algorithm>
#include <cstdio>
#include <iomanip>

#include "engine/store.hpp"
#include "nodes/c3d.hpp"
#include "nodes/detail/text_lines.hpp"
#include "pipelines/gait_store.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sweep.hpp"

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

void print_cycles_per_trial(const Store& s, std::ostream& out) {
  const CycleLabels l = read_cycle_labels(s);
  std::map<std::string, int> per_trial;  // every ingested trial, also those without kept cycles
  if (s.exists("/trials"))
    for (const auto& t : s.list("/trials")) per_trial[t] = 0;
  for (const auto& t : l.trial) per_trial[t]++;
  if (per_trial.size() > 200) {  // a synthetic (augment) store: one trial per cycle
    int lo = l.trial.empty() ? 0 : 1 << 30, hi = 0;
    for (const auto& [t, n] : per_trial) lo = std::min(lo, n), hi = std::max(hi, n);
    out << "  cycles per trial: " << per_trial.size() << " trials, " << lo << "-" << hi
        << " each (`gaitflow export --what cycles` lists them)\n";
    return;
  }
  out << "  cycles kept per trial:\n";
  std::string subject, line;
  for (const auto& [t, n] : per_trial) {
    const std::string sub = t.substr(0, t.find('_'));
    if (sub != subject && !line.empty()) {
      out << line << "\n";
      line.clear();
    }
    subject = sub;
    if (line.size() > 96) {  // wrap a subject of many trials
      out << line << ",\n";
      line.clear();
    }
    line += (line.empty() ? "    " : ", ") + t + " " + std::to_string(n);
  }
  if (!line.empty()) out << line << "\n";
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
  print_cycles_per_trial(s, out);
  if (s.has_attr("/cycles", "rule") && s.read_attr_string("/cycles", "rule") != "leg-angle")
    out << "  cycles: " << s.read_attr_string("/cycles", "rule") << " ("
        << (s.has_attr("/cycles", "foot") ? s.read_attr_string("/cycles", "foot") : std::string("?")) << " foot)\n";
  print_gait_info(s, out);
  if (s.has_attr("/", kSkippedTrialsAttr))
    out << "  trials skipped at ingest (missing files): " << s.read_attr_string("/", kSkippedTrialsAttr) << "\n";
  // Every result group, flagged when it was not computed from the cycles the store holds now;
  // identifications and sweeps by name, with their accuracies.
  if (s.is_group("/pca"))
    if (const std::string why = s.stale_reason("/pca"); !why.empty()) out << "  /pca  [" << why << "]\n";
  std::vector<SweepTable> sweeps;
  try {
    sweeps = read_sweep_tables(s);
  } catch (const std::exception&) {  // a damaged table: listed by key below
  }
  char buf[160];
  for (const char* group : {"sync", "models", "analysis", "angles", "identify", "openset", "sweeps"})
    if (s.exists(std::string("/") + group))
      for (const auto& k : s.list(std::string("/") + group)) {
        const std::string g = std::string("/") + group + "/" + k;
        const std::string why = s.stale_reason(g);
        const std::string flag = why.empty() ? "" : "  [" + why + "]";
        std::string line = g;
        try {
          if (std::string(group) == "identify") {
            const IdentifyResult r = read_identify_result(s, k);
            std::snprintf(buf, sizeof buf, ": accuracy %.1f%%, mean per-subject %.1f%% (%zu tests)", 100 * r.accuracy,
                          100 * r.mean_class_accuracy, r.test_count());
            line = result_name(r) + buf + "  id " + g;
          } else if (std::string(group) == "openset") {
            const std::string def = s.read_attr_string(g, "default_norm");
            std::snprintf(buf, sizeof buf, ": open set, %s EER %.1f%% (cycles), threshold %.4g (%s)", def.c_str(),
                          100 * s.read_attr_double(g + "/" + def, "cycle_eer"),
                          s.read_attr_double(g + "/" + def, "cycle_threshold"),
                          s.read_attr_string(g, "calibration").c_str());
            line = g + buf;
          } else if (std::string(group) == "sweeps") {
            for (const auto& t : sweeps)
              if (t.key == k) {
                line = sweep_name(t.protocol, t.grid) + ": " + std::to_string(t.accuracy.size()) + " points";
                if (const auto b = best_row(t); b >= 0) {
                  std::snprintf(buf, sizeof buf, ", best accuracy %.1f%% at ",
                                100 * t.accuracy[static_cast<std::size_t>(b)]);
                  line += buf + sweep_row_names(s, t)[static_cast<std::size_t>(b)];
                }
                line += "  id " + g;
              }
          }
        } catch (const std::exception&) {  // an old or damaged group: listed by its key
          line = g;
        }
        out << "  " << line << flag << "\n";
      }
}

void print_c3d_info(const C3dInfo& i, const std::string& path, std::ostream& out) {
  out << path << ": C3D, " << i.points << " points, " << i.frames << " frames (from frame " << i.first_frame
      << ") at " << i.rate << " Hz, units " << text::quoted(i.units) << "\n";
  out << "  analog: " << i.analog_channels << " channels at " << i.analog_rate << " Hz (" << i.analog_per_frame
      << " samples per frame; not used)\n";
  if (!i.marker_set.empty()) out << "  marker set: " << i.marker_set << "\n";
  else out << "  marker set: none fits (" << i.marker_set_error << ")\n";
  std::string labels;
  for (const auto& l : i.labels) labels += (labels.empty() ? "" : " ") + text::printable(l, 32);
  out << "  labels: " << labels << "\n";
  out << "  events: " << i.events.size() << (i.events.empty() ? "" : " (side kind time_s)") << "\n";
  for (const auto& e : i.events) out << "    " << e.side << " " << e.kind << " " << e.time_s << "\n";
}

}  // namespace gaitflow
