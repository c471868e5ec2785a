#pragma once
// Helpers shared by the tests: where the real CMU data is, temp dirs, running the CLI.
#include <catch2/catch.hpp>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>

namespace gaitflow::test {

/// The real CMU data: $GAITFLOW_DATA, else ../shared/data/cmu beside the project.
/// Returns "" when it is absent; a real-data test must then call require_data().
inline std::string data_dir() {
  if (const char* e = std::getenv("GAITFLOW_DATA"); e && *e) return e;
  std::filesystem::path p = std::filesystem::path(GAITFLOW_SOURCE_DIR) / ".." / "shared" / "data" / "cmu";
  if (std::filesystem::exists(p / "asfamc")) return std::filesystem::canonical(p).string();
  return "";
}

/// A test that needs something this machine may lack (the data, a tool): when `available` is
/// false it fails under CI (with `ci_message`) and is otherwise skipped loudly (`skip_message`).
#define GAITFLOW_REQUIRE_TOOL(available, ci_message, skip_message) \
  do {                                                             \
    if (!(available)) {                                            \
      if (std::getenv("CI")) FAIL(ci_message);                     \
      WARN(skip_message);                                          \
      return;                                                      \
    }                                                              \
  } while (0)

/// Real-data tests: fail under CI when the data is missing, otherwise skip loudly.
#define GAITFLOW_REQUIRE_DATA()                                                                                     \
  GAITFLOW_REQUIRE_TOOL(!::gaitflow::test::data_dir().empty(), "CMU data not found (set GAITFLOW_DATA); CI is set", \
                        "CMU data not found: real-data test not run")

/// A fresh empty directory under the system temp dir, removed at scope exit.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    std::random_device rd;
    path = std::filesystem::temp_directory_path() / ("gaitflow-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::string operator/(const std::string& name) const { return (path / name).string(); }
};

/// The bytes of a file ("" when it cannot be read).
inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

/// Runs the gaitflow CLI with `args`; returns its exit code. Output goes to `log` if given.
inline int run_cli(const std::string& args, const std::string& log = "") {
  std::string cmd = std::string(GAITFLOW_BINARY) + " " + args;
  cmd += log.empty() ? " >/dev/null 2>&1" : " >" + log + " 2>&1";
  int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/// `gaitflow ingest` of the real data into `store`: `trials` ("" = the command's default set),
/// then `extra` arguments; output to `log` if given. Returns the exit code.
inline int ingest(const std::string& store, const std::string& trials, const std::string& extra = "",
                  const std::string& log = "") {
  return run_cli("ingest --store '" + store + "' --data '" + data_dir() + "'" +
                     (trials.empty() ? "" : " --trials " + trials) + extra,
                 log);
}

/// One store ingested from the real paper set, shared by the real-data tests of an executable
/// (ingested once, on first use; removed at exit). Tests that change it work on a copy.
inline const std::string& paper_store() {
  static TempDir dir;
  static const std::string path = [] {
    const std::string p = dir / "paper.h5";
    REQUIRE(ingest(p, "paper") == 0);
    return p;
  }();
  return path;
}

}  // namespace gaitflow::test
