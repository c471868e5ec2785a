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

/// Real-data tests: fail under CI when the data is missing, otherwise skip loudly.
#define GAITFLOW_REQUIRE_DATA()                                                        \
  do {                                                                                 \
    if (::gaitflow::test::data_dir().empty()) {                                        \
      if (std::getenv("CI")) FAIL("CMU data not found (set GAITFLOW_DATA); CI is set"); \
      WARN("CMU data not found: real-data test not run");                              \
      return;                                                                          \
    }                                                                                  \
  } while (0)

/// A fresh empty directory under the system temp dir, removed at scope exit.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    std::random_device rd;
    path = std::filesystem::temp_directory_path() /
           ("gaitflow-test-" + std::to_string(rd()) + std::to_string(rd()));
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

}  // namespace gaitflow::test
