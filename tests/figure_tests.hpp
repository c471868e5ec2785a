#pragma once
// Helpers shared by the tests of `gaitflow plot` and `gaitflow report` (scripts/plot.py and
// scripts/report.py, run by Debian's python3).
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "tests_common.hpp"

namespace gaitflow::test {

/// Debian's python3 with matplotlib + h5py + numpy, which scripts/plot.py and report.py need.
inline bool figure_python_available() {
  return std::system("/usr/bin/python3 -c 'import matplotlib, h5py, numpy' >/dev/null 2>&1") == 0;
}

/// Tests that run the figure scripts: fail under CI without their python, else skip loudly.
/// `what` names the test in the message ("plot", "report").
#define GAITFLOW_REQUIRE_FIGURE_PYTHON(what)                                                     \
  GAITFLOW_REQUIRE_TOOL(::gaitflow::test::figure_python_available(),                             \
                        "/usr/bin/python3 lacks matplotlib/h5py/numpy; CI is set",               \
                        "/usr/bin/python3 with python3-matplotlib, python3-h5py, python3-numpy " \
                        "not found: " what " test not run")

/// The set-up of a figure test (TEST_CASE_METHOD): a temp dir, and the log the commands write.
struct FigureRun {
  TempDir dir;
  const std::string log = dir / "log.txt";
};

/// `gaitflow <command> --store '<store>' --out '<out>'` and `extra`, output to `log`; its exit code.
inline int run_into(const std::string& command, const std::string& store, const std::filesystem::path& out,
                    const std::string& log, const std::string& extra = "") {
  return run_cli(command + " --store '" + store + "' --out '" + out.string() + "'" + extra, log);
}

/// A store with the models the figures draw: every trial ingested, then `train` for the whole
/// action and per subject (output to `log`).
inline void ingest_and_train(const std::string& store, const std::string& log) {
  REQUIRE(ingest(store, "", "", log) == 0);
  REQUIRE(run_cli("train --store '" + store + "'", log) == 0);
  REQUIRE(run_cli("train --store '" + store + "' --scope subject", log) == 0);
}

/// `command` (plot, report) on a missing store and, where the figure python is there (the
/// script itself reads the store), on a file that is not HDF5: both fail, the message names the
/// store or HDF5, and the output directory gets no `product`.
inline void check_refuses_bad_stores(const std::string& command, const std::string& product) {
  TempDir dir;
  const std::string log = dir / "log.txt";
  const std::filesystem::path out = dir.path / "out";
  const int missing = run_into(command, dir / "no_such.h5", out, log);
  INFO(slurp(log));
  CHECK(missing != 0);
  CHECK(slurp(log).find("no_such.h5") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(out / product));
  if (!figure_python_available()) return;
  const std::string junk = dir / "junk.h5";
  std::ofstream(junk) << "this is not an HDF5 file\n";
  const int unreadable = run_into(command, junk, out, log);
  INFO(slurp(log));
  CHECK(unreadable != 0);
  CHECK(slurp(log).find("HDF5") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(out / product));
}

}  // namespace gaitflow::test
