// `gaitflow plot` end to end: the paper store's figures (drawn once by `gaitflow paper` for the
// figure tests) are every one a real PNG of some size; plot.py itself on small stores: every
// format, --dpi, every path printed, runs with the same confusion matrix drawn once. A missing or
// non-HDF5 store fails; a store holding nothing to draw is skipped figure by figure, not an error.
#include <cstdint>
#include <fstream>
#include <iterator>
#include <vector>

#include "figure_tests.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {

const std::vector<std::string> kFigures = {
    "dataset_cycles.png",   "segmentation_S07.png", "segmentation_S35.png", "pca_variance.png",
    "sync_before_after.png", "sync_pair.png",       "disparity_path.png",  "distance_matrix.png",
    "model_mean_sigma.png", "model_3d.png",         "subject_models.png",  "analysis_cosines_02_01c0-05_01c0-07_02c0.png",
    "analysis_angles_02_01c0-05_01c0-07_02c0.png", "gait_events_07_01.png", "joint_angles.png",
};

void require_png(const fs::path& p) {
  INFO(p.string());
  REQUIRE(fs::exists(p));
  const std::string bytes = slurp(p.string());
  REQUIRE(bytes.size() > 10 * 1024);
  REQUIRE(bytes.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) == 0);
}

}  // namespace

TEST_CASE("every figure of the paper store, drawn once for the figure tests", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  // `gaitflow paper`'s figures (the FIGURES list plot.py draws, drawn by the report's workers),
  // shared with test_report; plot.py's own main (every path printed) is checked on a small store.
  const fs::path paper = test::paper_figures();
  const fs::path out = paper / "figures";
  for (const auto& name : kFigures) require_png(out / name);
  // Titles and file names free of store keys; every figure in the manifest is a real PNG.
  const std::string manifest =
      test::check_manifest(out, "png", test::result_keys((paper / "paper.h5").string()), kFigures.size());
  CHECK(manifest.find("\"footnote\": \"/sync/b10_mu0.05_D40_") != std::string::npos);  // the key, as a footnote
  CHECK(manifest.find("Disparity path of ") != std::string::npos);
  CHECK(manifest.find("Cycle segmentation, subject 07") != std::string::npos);
  // Fixed margins instead of tight_layout (issue 20): no figure has text outside it or panels
  // whose labels overlap, as drawn (one line per PNG of the manifest).
  std::size_t files = 0;
  for (std::size_t at = 0; (at = manifest.find("\"file\": \"", at)) != std::string::npos; ++at) ++files;
  std::ifstream check((paper / "layout_check.txt").string());
  std::size_t lines = 0;
  for (std::string line; std::getline(check, line); ++lines) {
    INFO(line);
    CHECK(line.size() > 4);
    CHECK(line.substr(line.size() - 4) == ": ok");
  }
  CHECK(files >= kFigures.size());
  CHECK(lines == files);
}

TEST_CASE_METHOD(test::FigureRun, "plot.write_png: Pillow reads back the canvas's pixels and dpi", "[plot]") {
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  // savefig(format="png") goes through write_png (filter none, deflate 1): the decoded file is the
  // rendered RGBA buffer, at the dpi asked for; with metadata to write, Pillow's encoder is used.
  const std::string py =
      "import io,sys\nsys.path.insert(0,sys.argv[1])\nimport plot\nimport numpy as np\nfrom PIL import Image\n"
      "fig,ax=plot.plt.subplots(figsize=(3,2))\nax.plot([0,1],[1,0],'o-')\nax.set_title(plot.PSI%1)\n"
      "b=io.BytesIO()\nfig.savefig(b,format='png',dpi=73,metadata=plot.SAVE_METADATA['png'])\n"
      "want=np.asarray(fig.canvas.buffer_rgba())\nim=Image.open(io.BytesIO(b.getvalue()))\n"
      "assert im.mode=='RGBA' and im.size==(219,146),(im.mode,im.size)\n"
      "assert np.array_equal(np.asarray(im),want)\nassert abs(im.info['dpi'][0]-73)<0.01,im.info\n"
      "m=io.BytesIO()\nfig.savefig(m,format='png',dpi=73,metadata={'Title':'x'})\n"
      "assert Image.open(io.BytesIO(m.getvalue())).text.get('Title')=='x'\nprint('ok')\n";
  const std::string cmd = "/usr/bin/python3 -c \"" + py + "\" '" + std::string(GAITFLOW_SOURCE_DIR) + "/scripts' >'" +
                          log + "' 2>&1";
  const int rc = std::system(cmd.c_str());
  INFO(slurp(log));
  CHECK(rc == 0);
  CHECK(slurp(log) == "ok\n");
}

TEST_CASE_METHOD(test::FigureRun, "figures drawn on a kept figure are byte for byte those drawn afresh", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  // The confusion, gait-events and segmentation figures are drawn on one figure per process and
  // shape, its data replaced per key (plot.py kept_figure, issue 20): the paper's figures (two
  // drawing processes, the figure server) against every figure made anew (GAITFLOW_FRESH_FIGURES)
  // in one process. PNGs of equal pixels are equal files (plot.write_png), so the bytes are compared.
  const fs::path paper = test::paper_figures();
  const fs::path fresh = dir.path / "fresh";
  const std::string cmd = "GAITFLOW_FRESH_FIGURES=1 /usr/bin/python3 '" + std::string(GAITFLOW_SOURCE_DIR) +
                          "/scripts/report.py' --quiet --jobs 1 --store '" + (paper / "paper.h5").string() +
                          "' --out '" + fresh.string() + "' >>'" + log + "' 2>&1";
  REQUIRE(std::system(cmd.c_str()) == 0);
  std::size_t kept = 0, files = 0;
  for (const auto& e : fs::directory_iterator(paper / "figures")) {
    if (e.path().extension() != ".png") continue;
    const std::string name = e.path().filename().string();
    INFO(name);
    ++files;
    for (const char* kind : {"confusion_", "gait_events_", "segmentation_"}) kept += name.rfind(kind, 0) == 0;
    CHECK(slurp(e.path().string()) == slurp((fresh / "figures" / name).string()));
  }
  CHECK(kept >= 30);  // 12 gait-events, 12 segmentation and the confusion figures: each process drew several
  std::size_t again = 0;
  for (const auto& e : fs::directory_iterator(fresh / "figures")) again += e.path().extension() == ".png";
  CHECK(again == files);
}

/// A small store with a sync (PCA, the sync set and its disparity paths) and the segmentation signal.
std::string small_synced_store(const test::TempDir& dir, const std::string& log) {
  const std::string store = dir / "small.h5";
  REQUIRE(test::ingest(store, "07_01,07_02,35_01,35_02", "", log) == 0);
  REQUIRE(test::run_cli("sync --store '" + store + "'", log) == 0);
  return store;
}

std::uint32_t png_width(const fs::path& p) {
  const std::string b = slurp(p.string());
  REQUIRE(b.size() > 24);
  std::uint32_t w = 0;
  for (int i = 16; i < 20; ++i) w = (w << 8) | static_cast<unsigned char>(b[static_cast<std::size_t>(i)]);
  return w;
}

TEST_CASE_METHOD(test::FigureRun, "plot --format svg|pdf and --dpi: every figure in that format", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  const std::string store = small_synced_store(dir, log);
  const auto keys = test::result_keys(store);
  REQUIRE(!keys.empty());
  for (const std::string format : {"svg", "pdf"}) {
    const fs::path out = dir.path / format;
    REQUIRE(test::run_into("plot", store, out, log, " --format " + format) == 0);
    const std::string printed = slurp(log);
    INFO(printed);
    const std::string manifest = test::check_manifest(out, format, keys, 7);
    for (const char* f : {"segmentation_S07.", "sync_pair.", "disparity_path.", "pca_variance."}) {
      CHECK(fs::exists(out / (f + format)));
      CHECK(printed.find((out / (f + format)).string()) != std::string::npos);  // each path is printed
    }
  }
  // --dpi scales the pixels: half the dpi, half the width (the default is 110).
  const fs::path lo = dir.path / "dpi55", hi = dir.path / "dpi110";
  REQUIRE(test::run_into("plot", store, lo, log, " --dpi 55") == 0);
  REQUIRE(test::run_into("plot", store, hi, log) == 0);
  test::check_manifest(lo, "png", keys, 7);
  const auto wl = png_width(lo / "pca_variance.png"), wh = png_width(hi / "pca_variance.png");
  CHECK(wh == 1320);  // 12 in at 110 dpi
  CHECK(wl == 660);
}

TEST_CASE("plot and report refuse a bad --format or --dpi with exit 2", "[plot][report][cli]") {
  test::TempDir dir;
  const std::string log = dir / "log.txt";
  const std::string store = dir / "none.h5";
  for (const std::string& bad : {std::string("plot --format jpg"), std::string("plot --dpi 5"),
                                 std::string("plot --dpi 5000"), std::string("report --format pdf"),
                                 std::string("report --dpi 0")}) {
    INFO(bad);
    CHECK(test::run_cli(bad + " --store '" + store + "' --out '" + (dir / "o") + "'", log) == 2);
    const std::string msg = slurp(log);
    INFO(msg);
    CHECK(msg.find(bad.find("format") != std::string::npos ? "--format" : "--dpi") != std::string::npos);
    CHECK_FALSE(fs::exists(dir.path / "o"));
  }
}

TEST_CASE_METHOD(test::FigureRun, "plot on a store ingested without the leg-angle signal skips segmentation",
                 "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  const std::string store = dir / "old.h5";
  REQUIRE(test::ingest(store, "07_01,07_02", "", log) == 0);
  // An older store: the same, less the datasets gaitflow added later.
  const std::string strip = "/usr/bin/python3 -c \"import h5py,sys\nf=h5py.File(sys.argv[1],'r+')\n"
                            "[f['trials'][t].pop(n) for t in f['trials'] for n in ('leg_angle','maxima','maxima_kind')]\" '" +
                            store + "'";
  REQUIRE(std::system(strip.c_str()) == 0);
  const fs::path out = dir.path / "figures";
  REQUIRE(test::run_into("plot", store, out, log) == 0);
  const std::string printed = slurp(log);
  INFO(printed);
  CHECK(printed.find("re-ingest") != std::string::npos);
  CHECK(fs::exists(out / "dataset_cycles.png"));
  CHECK_FALSE(fs::exists(out / "segmentation_S07.png"));
}

TEST_CASE_METHOD(test::FigureRun, "plot skips the figures a store has no data for", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  const std::string store = dir / "ingested.h5";
  REQUIRE(test::ingest(store, "", "", log) == 0);
  const fs::path out = dir.path / "figures";
  const int rc = test::run_into("plot", store, out, log);
  const std::string printed = slurp(log);
  INFO(printed);
  REQUIRE(rc == 0);
  CHECK(printed.find("skipped") != std::string::npos);
  for (const auto& name : {"sync_before_after.png", "model_3d.png", "analysis_cosines.png"})
    CHECK_FALSE(fs::exists(out / name));
}

TEST_CASE("plot fails on a missing or unreadable store", "[plot]") {
  test::check_refuses_bad_stores("plot", "pca_variance.png");
}

/// Copies of /identify/<from> as /identify/<to_k>, each with `alpha` set to alphas[k] and, where
/// bump[k], one confusion cell moved to the next double up (a matrix that differs by one ulp).
void copy_runs(const std::string& store, const std::string& from, const std::vector<std::string>& to,
               const std::vector<double>& alphas, const std::vector<bool>& bump) {
  std::string py = "import h5py,numpy as np,sys\nf=h5py.File(sys.argv[1],'r+')\ng=f['identify']\n";
  for (std::size_t k = 0; k < to.size(); ++k) {
    // Dataset by dataset (h5py's Group.copy crashed on these files).
    py += "s=g['" + from + "']\nd=g.create_group('" + to[k] + "')\nfor n in s: d.create_dataset(n,data=s[n][()])\n" +
          "for a in s.attrs: d.attrs[a]=s.attrs[a]\nd.attrs['alpha']=" + std::to_string(alphas[k]) + "\n";
    if (bump[k])
      py += "c=g['" + to[k] + "/confusion'][:]\nc[0,0]=np.nextafter(c[0,0],np.inf)\ng['" + to[k] +
            "/confusion'][...]=c\n";
  }
  const std::string cmd = "/usr/bin/python3 -c \"" + py + "\" '" + store + "'";
  REQUIRE(std::system(cmd.c_str()) == 0);
}

std::size_t confusion_files(const fs::path& dir) {
  std::size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir)) n += e.path().filename().string().rfind("confusion_", 0) == 0;
  return n;
}

TEST_CASE_METHOD(test::FigureRun, "runs with exactly equal confusion matrices share one figure", "[plot][report][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  const std::string store = dir / "two.h5";
  REQUIRE(test::ingest(store, "07_01,07_02,35_01,35_02", "", log) == 0);
  REQUIRE(test::run_cli("identify --store '" + store + "' --protocol fullcycle", log) == 0);
  const auto runs = Store::open_read(store).list("/identify");
  REQUIRE(runs.size() == 1);
  // The run at alpha 1 and a copy at alpha 0: the same matrix. A copy at alpha 4 one ulp away: its own.
  copy_runs(store, runs[0], {"fullcycle_same_alpha0", "fullcycle_ulp_alpha4"}, {0.0, 4.0}, {false, true});

  const fs::path out = dir.path / "figures";
  REQUIRE(test::run_into("plot", store, out, log) == 0);
  INFO(slurp(log));
  CHECK(confusion_files(out) == 2);
  CHECK(fs::exists(out / "confusion_fullcycle.png"));         // the alpha-1 run (the defaults) names the pair
  CHECK(fs::exists(out / "confusion_fullcycle_alpha4.png"));  // one ulp apart: drawn on its own
  CHECK_FALSE(fs::exists(out / "confusion_fullcycle_alpha0.png"));
  const std::string manifest = test::check_manifest(out, "png", test::result_keys(store), 2);
  CHECK(manifest.find("α = 0, 1\\n") != std::string::npos);  // the shared figure's title names both runs
  CHECK(manifest.find("\"fullcycle_same_alpha0\"") != std::string::npos);  // in its keys
  CHECK(manifest.find("(+ 1 more)") != std::string::npos);  // and its footnote

  // The report embeds each figure once; the second run of the pair links to it.
  const fs::path rep = dir.path / "report";
  REQUIRE(test::run_into("report", store, rep, log) == 0);
  const std::string html = slurp((rep / "report.html").string());
  CHECK(confusion_files(rep / "figures") == 2);
  std::size_t images = 0, files = 0;
  for (std::size_t p = html.find("<img src=\"data:image/png;base64,"); p != std::string::npos;
       p = html.find("<img src=\"data:image/png;base64,", p + 1))
    ++images;
  for (const auto& e : fs::directory_iterator(rep / "figures")) files += e.path().extension() == ".png";
  CHECK(images == files);
  CHECK(html.find("fullcycle_same_alpha0: the same confusion matrix as <a href=\"#fig-") != std::string::npos);
}
