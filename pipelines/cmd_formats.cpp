// `gaitflow compare-formats`: the same trials read from AMC and from another format (the cgspeed
// BVH, C3D), compared limb by limb (nodes/format_alignment.hpp; method.md "Cross-format alignment").
#include <cstdio>
#include <iostream>
#include <fstream>
#include <map>
#include <optional>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "nodes/body_model.hpp"
#include "nodes/format_alignment.hpp"
#include "nodes/format_calibration.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/identify_protocols.hpp"
#include "pipelines/ingest.hpp"

namespace gaitflow::cli {

void add_format_commands(CLI::App& app, Action& action) {
  struct Opts {
    std::string data, trials = "paper", markers = "anatomical", write_calibration, calibration;
    Format other = Format::Bvh;
    bool per_trial = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "compare-formats",
      "Per-limb angle between the postures of the AMC reading of each trial and its reading in another\n"
      "format (frame by frame, world frame; the cgspeed BVH's T-pose frame is already dropped by the\n"
      "reader). Trials without both files are listed and skipped.\n"
      "Example: gaitflow compare-formats --data ~/cmu --trials paper --format bvh");
  add_data_option(cmd, o->data);
  cmd->add_option("--trials", o->trials, "trial ids SS_TT,... | paper | all")->capture_default_str();
  add_enum_option(cmd, "--format", o->other, kFormatNames, "the format compared with AMC: bvh | c3d");
  cmd->add_flag("--per-trial", o->per_trial, "also print each trial's mean per limb");
  cmd->add_option("--write-calibration", o->write_calibration,
                  "C3D: learn per-joint offsets from the compared trials (all, and without each subject) and write "
                  "them to this JSON file (nodes/format_calibration.hpp)");
  cmd->add_option("--format-calibration", o->calibration,
                  "C3D: apply this calibration before comparing, leave-one-subject-out (a trial of subject s gets "
                  "the offsets learned without s)")
      ->check(CLI::ExistingFile);
  add_markers_option(cmd, o->markers, "the C3D readings' set")->capture_default_str();
  on_run(cmd, action, [o] {
    if (o->other != Format::Bvh && o->other != Format::C3d) throw UsageError("--format must be bvh or c3d");
    if ((!o->write_calibration.empty() || !o->calibration.empty()) && o->other != Format::C3d)
      throw UsageError("--write-calibration and --format-calibration take --format c3d");
    if (!o->write_calibration.empty() && !o->calibration.empty())
      throw UsageError("--write-calibration learns from the readings as the marker set gives them: not with "
                       "--format-calibration");
    std::optional<FormatCalibration> calibration;
    if (!o->calibration.empty()) calibration = read_format_calibration(o->calibration);
    std::vector<std::pair<std::string, std::pair<Joints, Joints>>> pairs;  // for --write-calibration
    const std::string data = resolve_data_dir(o->data);
    std::map<std::string, std::vector<double>> mean_of, sys_of, p95_of, max_of;
    std::vector<std::string> skipped;
    double total = 0, frames = 0;
    int compared = 0;
    char buf[256];
    for (const std::string& id : select_trials(o->trials, data)) {
      const auto amc = find_trial(id, data, Format::Amc), other = find_trial(id, data, o->other);
      if (!amc || !other) {
        skipped.push_back(id);
        continue;
      }
      Joints a, b;
      try {
        a = load_joints(*amc);
        TrialSpec spec = *other;
        if (o->other == Format::C3d) spec.markers = o->markers;
        b = load_joints(spec);
        if (calibration) apply_joint_offsets(b, offsets_for(*calibration, id.substr(0, id.find('_')), o->calibration));
      } catch (const InputError& e) {
        skipped.push_back(id + " (" + e.what() + ")");
        continue;
      }
      const FormatDifference d = compare_readings(a, b);
      if (!o->write_calibration.empty()) pairs.push_back({id, {a, b}});
      ++compared;
      total += d.mean_deg * d.frames;
      frames += d.frames;
      if (o->per_trial) std::cout << "trial " << id << " (" << d.frames << " frames):";
      for (const auto& l : d.limbs) {
        mean_of[l.limb].push_back(l.mean_deg);
        sys_of[l.limb].push_back(l.systematic_deg);
        p95_of[l.limb].push_back(l.p95_deg);
        max_of[l.limb].push_back(l.max_deg);
        if (o->per_trial) {
          std::snprintf(buf, sizeof buf, " %s %.2f", l.limb.c_str(), l.mean_deg);
          std::cout << buf;
        }
      }
      if (o->per_trial) std::cout << "\n";
    }
    if (!compared) throw DataError("compare-formats: no trial has both an AMC and a " +
                                   std::string(name_of(kFormatNames, o->other)) + " file under " + data);
    std::cout << "AMC vs " << name_of(kFormatNames, o->other) << ": " << compared << " trials, "
              << static_cast<long long>(frames) << " frames; angle between the limbs' directions (degrees)\n"
              << "limb            mean   p95   max  systematic (mean over trials; largest)\n";
    for (std::size_t l = 0; l < static_cast<std::size_t>(kLimbs); ++l) {
      const std::string name = std::string(kLimbTable[l].name);
      auto avg = [](const std::vector<double>& v) {
        double s = 0;
        for (double x : v) s += x;
        return v.empty() ? 0.0 : s / static_cast<double>(v.size());
      };
      auto mx = [](const std::vector<double>& v) {
        double m = 0;
        for (double x : v) m = std::max(m, x);
        return m;
      };
      std::snprintf(buf, sizeof buf, "%-14s %5.2f %5.2f %5.1f  %5.2f; %5.2f\n", name.c_str(), avg(mean_of[name]),
                    avg(p95_of[name]), mx(max_of[name]), avg(sys_of[name]), mx(sys_of[name]));
      std::cout << buf;
    }
    std::snprintf(buf, sizeof buf, "all limbs      %5.2f\n", frames > 0 ? total / frames : 0.0);
    std::cout << buf;
    if (!o->write_calibration.empty()) {
      std::vector<PairedReading> paired;
      for (const auto& [id, ab] : pairs) paired.push_back({id, id.substr(0, id.find('_')), &ab.first, &ab.second});
      FormatCalibration c = learn_format_calibration(paired);
      c.markers = o->markers;
      std::ofstream out(o->write_calibration, std::ios::binary | std::ios::trunc);
      out << format_calibration_json(c);
      if (!out.flush()) throw UsageError("--write-calibration: cannot write " + o->write_calibration);
      std::cout << "format calibration from " << paired.size() << " trials (" << c.without.size()
                << " leave-one-subject-out sets) -> " << o->write_calibration << "\n";
    }
    if (!skipped.empty()) {
      std::cout << "skipped (" << skipped.size() << ", no file of both formats):";
      for (const auto& s : skipped) std::cout << " " << s;
      std::cout << "\n";
    }
    return 0;
  });

  struct XOpts {
    XformatIngestOptions o;
    std::string data, trials, formats = "bvh,c3d";
  };
  auto x = std::make_shared<XOpts>();
  CLI::App* xc = app.add_subcommand(
      "ingest-xformat",
      "Reads the second-format files (cgspeed BVH, C3D) of the store's trials into /xformat: the test cycles\n"
      "of `identify --holdout xformat` (cross-format trial-disjoint), never used for training. Trials without\n"
      "a file of a format are listed and skipped.\n"
      "Example: gaitflow ingest-xformat --store paper.h5 --data ~/cmu --formats bvh,c3d");
  add_store_option(xc, x->o.store);
  add_data_option(xc, x->data);
  xc->add_option("--trials", x->trials, "trial ids SS_TT,... (default: every trial of the store)");
  xc->add_option("--formats", x->formats, "comma-separated: bvh, c3d")->capture_default_str();
  xc->add_option("--format-calibration", x->o.format_calibration,
                 "C3D: per-joint offsets from compare-formats --write-calibration, applied leave-one-subject-out (a "
                 "reading of subject s gets the offsets learned without s; refused when only s's trials made them)")
      ->check(CLI::ExistingFile);
  add_markers_option(xc, x->o.markers, "the C3D readings' set")->capture_default_str();
  add_threads_option(xc, x->o.threads);
  on_run(xc, action, [x] {
    x->o.data_dir = resolve_data_dir(x->data);
    if (!x->trials.empty()) x->o.trials = select_trials(x->trials, x->o.data_dir);
    x->o.formats.clear();
    for (std::size_t pos = 0; pos <= x->formats.size();) {
      const std::size_t comma = std::min(x->formats.find(',', pos), x->formats.size());
      x->o.formats.push_back(parse_enum(kFormatNames, x->formats.substr(pos, comma - pos), "--formats"));
      pos = comma + 1;
    }
    const XformatIngestSummary sum = run_ingest_xformat(x->o);
    std::cout << "ingested " << sum.readings << " second-format readings: " << sum.cycles << " test cycles in /xformat\n";
    // "SS_TT fmt: no file" grouped per format on one line; other reasons one per line.
    std::map<std::string, std::string> no_file;
    for (const auto& s : sum.skipped) {
      const auto colon = s.find(": no file");
      if (colon != std::string::npos && colon + 9 == s.size()) {
        const auto space = s.find(' ');
        no_file[s.substr(space + 1, colon - space - 1)] += " " + s.substr(0, space);
      } else {
        std::cout << "skipped " << s << "\n";
      }
    }
    for (const auto& [fmt, ids] : no_file) std::cout << "no " << fmt << " file:" << ids << "\n";
    return 0;
  });
}

}  // namespace gaitflow::cli
