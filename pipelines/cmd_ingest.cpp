// `gaitflow ingest` and `gaitflow info`.
#include <iomanip>
#include <iostream>
#include <map>
#include <set>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/c3d.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/info.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow::cli {

void add_ingest_commands(CLI::App& app, Action& action) {
  struct Opts {
    std::string store, data, trials = "paper", markers;
    Format format = Format::Auto;
    PostureFrame frame = PostureFrame::Heading;
    CycleChoice cycles;
    int threads = 0;
    bool force = false, skip_missing = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* ing =
      app.add_subcommand("ingest",
                         "Parse CMU trials, build the 15-joint body model, split walking cycles and write postures.\n"
                         "Example: gaitflow ingest --store paper.h5 --trials paper --data ~/cmu");
  add_store_option(ing, o->store, "HDF5 store to write (replaced atomically)");
  add_data_option(ing, o->data);
  ing->add_option("--trials", o->trials, "paper | all | SS_TT,SS_TT,...")->capture_default_str();
  add_enum_option(ing, "--format", o->format, kFormatNames);
  add_enum_option(ing, "--frame", o->frame, kPostureFrameNames,
                  "posture frame: " + enum_choices(kPostureFrameNames, " | "));
  add_enum_option(ing, "--cycles", o->cycles.rule, kCycleRuleNames,
                  "cycle boundaries: leg-angle (the paper's: maxima of the angle between the legs, left leg behind) "
                  "| heel-strike (one heel strike of --cycle-foot to the next, Zeni et al. 2008 events)");
  add_enum_option(ing, "--cycle-foot", o->cycles.foot, kFootNames,
                  "the foot whose heel strikes delimit --cycles heel-strike cycles: left | right");
  add_enum_option(ing, "--gait-events", o->cycles.events, kEventMethodNames,
                  "the events the strides (gait parameters) and heel-strike cycles use: zeni (default) | oconnor; "
                  "both methods' events are stored");
  add_markers_option(ing, o->markers, "default: detect CMU, then Plug-in Gait");
  add_threads_option(ing, o->threads);
  ing->add_flag("--force", o->force, "replace the store even if a newer gaitflow wrote it (schema_version > 1)");
  ing->add_flag("--skip-missing", o->skip_missing,
                "ingest the trials found and skip those without files (listed on stderr and in the store's "
                "root attribute skipped_trials); without it a missing trial stops ingest, naming every one");
  on_run(ing, action, [o] {
    IngestOptions opt;
    opt.store = o->store;
    opt.frame = o->frame;
    opt.cycles = o->cycles;
    const Format fmt = o->format;
    opt.data_dir = resolve_data_dir(o->data);
    opt.threads = o->threads;
    opt.force = o->force;
    opt.trials =
        locate_trials(select_trials(o->trials, opt.data_dir), opt.data_dir, fmt, o->skip_missing, &opt.skipped);
    for (TrialSpec& t : opt.trials) t.markers = o->markers;
    if (!opt.skipped.empty()) {
      std::string list;
      for (const auto& id : opt.skipped) list += (list.empty() ? "" : ",") + id;
      std::cerr << "ingest: skipped " << opt.skipped.size() << " trials without "
                << (fmt == Format::Auto ? "motion" : format_name(fmt)) << " files under " << opt.data_dir << ": "
                << list << "\n";
    }
    const IngestSummary s = run_ingest(opt);
    std::cout << "ingested " << s.trials << " trials: " << s.cycles << " cycles kept, " << s.discarded << " discarded, "
              << s.postures << " postures -> " << opt.store << " (" << std::fixed << std::setprecision(3) << s.seconds
              << " s)\n";
    return 0;
  });

  auto info_path = std::make_shared<std::string>(), info_markers = std::make_shared<std::string>();
  CLI::App* info = app.add_subcommand("info",
                                      "Print what a store holds, or what a C3D file holds (points, rate, units, "
                                      "analog channels, labels, marker set, events).\n"
                                      "Examples: gaitflow info paper.h5\n          gaitflow info trial.c3d");
  info->add_option("store", *info_path, "HDF5 store, or a .c3d file")->required();
  add_markers_option(info, *info_markers, "the set to check the file against");
  on_run(info, action, [info_path, info_markers] {
    const std::string& p = *info_path;
    const bool c3d = p.size() > 4 && (p.substr(p.size() - 4) == ".c3d" || p.substr(p.size() - 4) == ".C3D");
    if (c3d) print_c3d_info(read_c3d_info(p, *info_markers), p, std::cout);
    else print_store_info(p, std::cout);
    return 0;
  });

  auto pack_in = std::make_shared<std::string>(), pack_out = std::make_shared<std::string>();
  CLI::App* pack = app.add_subcommand(
      "pack",
      "Write a store as one self-contained HDF5 file (schema_version 1): a store is its root file and\n"
      "the part files in <store>.parts/ (docs/store.md, \"Files on disk\"); the packed file needs no\n"
      "links (to mail, to archive, for readers that do not follow external links, or to rename a store).\n"
      "Its next write turns it into root and parts again.\n"
      "Example: gaitflow pack paper.h5 paper-single.h5");
  pack->add_option("store", *pack_in, "the store")->required();
  pack->add_option("out", *pack_out, "the single file to write (replaced if it is a store)")->required();
  on_run(pack, action, [pack_in, pack_out] {
    pack_store(*pack_in, *pack_out, producer_string());
    std::cout << "packed " << *pack_in << " -> " << *pack_out << "\n";
    return 0;
  });
}

}  // namespace gaitflow::cli
