// `gaitflow plot` end to end: the paper store (ingest, train all + subject, the analyze example)
// drawn by scripts/plot.py; every figure is a real PNG of some size. A missing or non-HDF5 store
// fails; a store holding nothing to draw is skipped figure by figure, not an error.
#include <fstream>
#include <iterator>
#include <vector>

#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {


/// Debian's python3 with matplotlib + h5py + numpy, which scripts/plot.py needs.
bool plot_python_available() {
  return std::system("/usr/bin/python3 -c 'import matplotlib, h5py, numpy' >/dev/null 2>&1") == 0;
}

#define GAITFLOW_REQUIRE_PLOT_PYTHON()                                                             \
  do {                                                                                             \
    if (!plot_python_available()) {                                                                \
      if (std::getenv("CI")) FAIL("/usr/bin/python3 lacks matplotlib/h5py/numpy; CI is set");      \
      WARN("/usr/bin/python3 with python3-matplotlib, python3-h5py, python3-numpy not found: "     \
           "plot test not run");                                                                   \
      return;                                                                                      \
    }                                                                                              \
  } while (0)

const std::vector<std::string> kFigures = {
    "pca_variance.png",     "sync_before_after.png", "distance_matrix.png",
    "model_mean_sigma.png", "model_3d.png",          "subject_models.png",
    "analysis_cosines.png", "analysis_angles.png",
};

void require_png(const fs::path& p) {
  INFO(p.string());
  REQUIRE(fs::exists(p));
  const std::string bytes = slurp(p.string());
  REQUIRE(bytes.size() > 10 * 1024);
  REQUIRE(bytes.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) == 0);
}

}  // namespace

TEST_CASE("plot draws every figure of the paper store", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_PLOT_PYTHON();
  test::TempDir dir;
  const std::string store = dir / "paper.h5";
  const std::string log = dir / "log.txt";
  const std::string s = " --store '" + store + "'";

  REQUIRE(test::run_cli("ingest" + s + " --data '" + test::data_dir() + "'", log) == 0);
  REQUIRE(test::run_cli("train" + s, log) == 0);
  REQUIRE(test::run_cli("train" + s + " --scope subject", log) == 0);
  REQUIRE(test::run_cli("analyze" + s +
                            " --cycles 02_01:0,05_01:0,07_02:0 --limbs hip,shoulders,right_arm,right_thigh",
                        log) == 0);

  const fs::path out = dir.path / "figures";
  const int rc = test::run_cli("plot" + s + " --out '" + out.string() + "'", log);
  INFO(slurp(log));
  REQUIRE(rc == 0);
  const std::string printed = slurp(log);
  for (const auto& name : kFigures) {
    require_png(out / name);
    CHECK(printed.find((out / name).string()) != std::string::npos);  // each path is printed
  }
}

TEST_CASE("plot skips the figures a store has no data for", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_PLOT_PYTHON();
  test::TempDir dir;
  const std::string store = dir / "ingested.h5";
  const std::string log = dir / "log.txt";
  REQUIRE(test::run_cli("ingest --store '" + store + "' --data '" + test::data_dir() + "'", log) == 0);
  const fs::path out = dir.path / "figures";
  const int rc = test::run_cli("plot --store '" + store + "' --out '" + out.string() + "'", log);
  const std::string printed = slurp(log);
  INFO(printed);
  REQUIRE(rc == 0);
  CHECK(printed.find("skipped") != std::string::npos);
  for (const auto& name : {"sync_before_after.png", "model_3d.png", "analysis_cosines.png"})
    CHECK_FALSE(fs::exists(out / name));
}

TEST_CASE("plot fails on a missing or unreadable store", "[plot]") {
  test::TempDir dir;
  const std::string log = dir / "log.txt";
  const fs::path out = dir.path / "figures";

  const int missing = test::run_cli("plot --store '" + (dir / "no_such.h5") + "' --out '" + out.string() + "'", log);
  INFO(slurp(log));
  CHECK(missing != 0);
  CHECK(slurp(log).find("no_such.h5") != std::string::npos);

  if (!plot_python_available()) return;  // the junk file is read by the script itself
  const std::string junk = dir / "junk.h5";
  std::ofstream(junk) << "this is not an HDF5 file\n";
  const int unreadable = test::run_cli("plot --store '" + junk + "' --out '" + out.string() + "'", log);
  INFO(slurp(log));
  CHECK(unreadable != 0);
  CHECK(slurp(log).find("HDF5") != std::string::npos);
  CHECK_FALSE(fs::exists(out / "pca_variance.png"));
}
