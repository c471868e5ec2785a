// `gaitflow export --what gait`: the gait events, strides, per-trial parameters and the event
// methods' agreement as tidy CSV tables (docs/outputs.md, "Gait tables").
#include <cmath>
#include <filesystem>

#include "engine/config.hpp"
#include "engine/store.hpp"
#include "pipelines/detail/csv.hpp"
#include "pipelines/export.hpp"
#include "pipelines/gait_store.hpp"

namespace gaitflow {

std::vector<std::string> export_gait_tables(const Store& st, const std::filesystem::path& dir) {
  std::vector<std::string> files;
  const std::vector<TrialGait> trials = read_trial_gaits(st);
  {
    csv::Table t(dir / "gait_events.csv", {"trial", "subject", "method", "side", "event", "frame", "time_s"});
    for (const TrialGait& tg : trials) {
      const std::string g = "/trials/" + tg.trial;
      const double fps = st.read_attr_double(g, "fps");
      if (!st.exists(g + "/events")) continue;
      for (const std::string& m : st.list(g + "/events")) {
        if (m == "file") continue;
        for (const char* side : kSideNames)
          for (const char* kind : {"heel_strike", "toe_off"}) {
            const std::string d = g + "/events/" + m + "/" + side + "_" + kind;
            if (!st.exists(d)) continue;
            for (std::int64_t f : st.read_i64(d).data) {
              t.text(tg.trial).text(subject_name(tg.subject)).text(m).text(side).text(kind);
              t.num(f).num(static_cast<double>(f) / fps);
              t.row();
            }
          }
      }
    }
    files.push_back(t.close());
  }
  {
    std::vector<std::string> cols{"trial", "subject", "side", "stride", "start", "stop"};
    for (const GaitParameter& p : kGaitParameters) cols.emplace_back(p.name);
    csv::Table t(dir / "gait_strides.csv", cols);
    for (const TrialGait& tg : trials)
      for (std::size_t i = 0; i < tg.strides.size(); ++i) {
        const Stride& s = tg.strides[i];
        t.text(tg.trial).text(subject_name(tg.subject)).text(kSideNames[s.side]).num(static_cast<std::int64_t>(i));
        t.num(s.start).num(s.stop);
        for (double v : s.values) std::isnan(v) ? t.empty() : t.num(v);
        t.row();
      }
    files.push_back(t.close());
  }
  {
    csv::Table t(dir / "gait_trials.csv",
                 {"trial", "subject", "parameter", "unit", "strides", "left", "right", "mean", "sd", "symmetry_index",
                  "normal_low", "normal_high", "normal_source", "limit_low", "limit_high", "outside_limits"});
    for (const TrialGait& tg : trials) {
      const GaitSummary g = summarize_strides(tg.strides);
      for (std::size_t p = 0; p < kGaitParameters.size(); ++p) {
        const GaitParameter& par = kGaitParameters[p];
        t.text(tg.trial).text(subject_name(tg.subject)).text(par.name).text(par.unit).num(
            static_cast<std::int64_t>(g.strides));
        for (double v : g.values[p]) std::isnan(v) ? t.empty() : t.num(v);
        if (par.normal_low == kNoRange) t.empty().empty().empty();
        else t.num(par.normal_low).num(par.normal_high).text(par.source);
        const double m = g.values[p][2];
        t.num(par.limit_low).num(par.limit_high).flag(std::isfinite(m) && (m < par.limit_low || m > par.limit_high));
        t.row();
      }
    }
    files.push_back(t.close());
  }
  const auto agree = read_event_agreement(st);
  if (!agree.empty()) {
    csv::Table t(dir / "gait_agreement.csv",
                 {"difference", "side", "event", "matched", "unmatched", "mean_ms", "sd_ms", "max_abs_ms"});
    const std::string diff = st.read_attr_string("/gait/agreement", "difference");
    for (const EventAgreement& a : agree) {
      t.text(diff).text(a.side).text(a.kind).num(static_cast<std::int64_t>(a.matched)).num(
          static_cast<std::int64_t>(a.unmatched));
      for (double v : {a.mean_ms, a.sd_ms, a.max_abs_ms}) std::isnan(v) ? t.empty() : t.num(v);
      t.row();
    }
    files.push_back(t.close());
  }
  bool any_file = false;
  for (const TrialGait& tg : trials) any_file = any_file || st.exists("/trials/" + tg.trial + "/events/file/side");
  if (any_file) {
    csv::Table t(dir / "gait_file_events.csv", {"trial", "subject", "side", "event", "time_s", "method", "minus_file_ms"});
    for (const TrialGait& tg : trials) {
      const std::string e = "/trials/" + tg.trial + "/events/file";
      if (!st.exists(e + "/side")) continue;
      const auto side = st.read_strings(e + "/side"), kind = st.read_strings(e + "/kind");
      const auto time = st.read_f64(e + "/time_s").data;
      for (const char* m : {"zeni", "oconnor"}) {
        const std::string d = e + "/" + m + "_minus_file_ms";
        if (!st.exists(d)) continue;
        const auto diff = st.read_f64(d).data;
        for (std::size_t i = 0; i < side.size() && i < kind.size() && i < time.size() && i < diff.size(); ++i) {
          t.text(tg.trial).text(subject_name(tg.subject)).text(side[i]).text(kind[i]).num(time[i]).text(m);
          std::isnan(diff[i]) ? t.empty() : t.num(diff[i]);
          t.row();
        }
      }
    }
    files.push_back(t.close());
  }
  return files;
}

}  // namespace gaitflow
