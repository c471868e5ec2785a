// `gaitflow plot` end to end: the paper store (ingest, train all + subject, the analyze example)
// drawn by scripts/plot.py; every figure is a real PNG of some size. A missing or non-HDF5 store
// fails; a store holding nothing to draw is skipped figure by figure, not an error.
#include <fstream>
#include <iterator>
#include <vector>

#include "figure_tests.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {

const std::vector<std::string> kFigures = {
    "pca_variance.png", "sync_before_after.png", "distance_matrix.png",  "model_mean_sigma.png",
    "model_3d.png",     "subject_models.png",    "analysis_cosines.png", "analysis_angles.png",
};

void require_png(const fs::path& p) {
  INFO(p.string());
  REQUIRE(fs::exists(p));
  const std::string bytes = slurp(p.string());
  REQUIRE(bytes.size() > 10 * 1024);
  REQUIRE(bytes.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) == 0);
}

}  // namespace

TEST_CASE_METHOD(test::FigureRun, "plot draws every figure of the paper store", "[plot][real]") {
  GAITFLOW_REQUIRE_DATA();
  GAITFLOW_REQUIRE_FIGURE_PYTHON("plot");
  const std::string store = dir / "paper.h5";
  test::ingest_and_train(store, log);
  REQUIRE(test::run_cli("analyze --store '" + store +
                            "' --cycles 02_01:0,05_01:0,07_02:0 --limbs hip,shoulders,right_arm,right_thigh",
                        log) == 0);

  const fs::path out = dir.path / "figures";
  const int rc = test::run_into("plot", store, out, log);
  INFO(slurp(log));
  REQUIRE(rc == 0);
  const std::string printed = slurp(log);
  for (const auto& name : kFigures) {
    require_png(out / name);
    CHECK(printed.find((out / name).string()) != std::string::npos);  // each path is printed
  }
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
