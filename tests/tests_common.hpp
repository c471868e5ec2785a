#pragma once
// Helpers shared by the tests: where the real CMU data is, temp dirs, running the CLI.
#include <catch2/catch.hpp>
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "engine/store.hpp"

namespace gaitflow::test {

/// Sets (or, with nullptr, unsets) an environment variable for one scope, for the code and the
/// commands a test runs; removes it at scope exit.
struct ScopedEnv {
  std::string name;
  ScopedEnv(std::string n, const char* value) : name(std::move(n)) {
    if (value) ::setenv(name.c_str(), value, 1);
    else ::unsetenv(name.c_str());
  }
  ~ScopedEnv() { ::unsetenv(name.c_str()); }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;
};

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

/// The bytes of a store: its root file, then each of its part files (`<store>.parts/`, by name) with
/// its name. Two stores of the same file name (in different directories) written alike compare
/// equal; the root names its parts after its own file name.
inline std::string store_bytes(const std::string& path) {
  namespace fs = std::filesystem;
  std::string out = slurp(path);
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(path + ".parts", ec)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  for (const auto& n : names) out += "\n--part " + n + "\n" + slurp(path + ".parts/" + n);
  return out;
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

/// The paper set ingested once for every test process of a build: GAITFLOW_TEST_CACHE_DIR
/// (build/test-cache)/paper-<key>.h5, key = the gaitflow binary's size and mtime and the data
/// folder, so a rebuilt binary or other data ingests anew. The first process that needs it
/// ingests under an flock (into a temp name, then renamed); the others wait and reuse it. One
/// ingest under ASan costs ~15 CPU-s and a dozen test processes needed one each. Never written
/// to after the rename: callers copy it (paper_store()).
inline std::string shared_paper_store() {
  namespace fs = std::filesystem;
  const fs::path dir = GAITFLOW_TEST_CACHE_DIR;
  fs::create_directories(dir);
  std::error_code ec;
  const auto size = fs::file_size(GAITFLOW_BINARY, ec);
  const auto mtime = fs::last_write_time(GAITFLOW_BINARY, ec).time_since_epoch().count();
  const std::string key =
      std::to_string(std::hash<std::string>{}(std::to_string(size) + ":" + std::to_string(mtime) + ":" + data_dir()));
  const std::string path = (dir / ("paper-" + key + ".h5")).string();
  const int fd = ::open((dir / "paper.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  REQUIRE(fd >= 0);
  REQUIRE(::flock(fd, LOCK_EX) == 0);
  if (!fs::exists(path)) {
    const std::string tmp = path + ".tmp." + std::to_string(::getpid());
    const int rc = ingest(tmp, "paper");
    // A copy, not a rename: a store of parts names its parts directory after its own name.
    if (rc == 0) gaitflow::copy_store(tmp, path);
    fs::remove(tmp, ec);
    fs::remove_all(tmp + ".parts", ec);
    fs::remove(tmp + ".lock", ec);  // the store lock ingest took on the temp name
    ::close(fd);  // releases the lock
    REQUIRE(rc == 0);
  } else {
    ::close(fd);
  }
  return path;
}

/// The paper store for one test process: a private copy of shared_paper_store() (made on first
/// use, removed at exit), so tests may write into it.
inline const std::string& paper_store() {
  static TempDir dir;
  static const std::string path = [] {
    const std::string p = dir / "paper.h5";
    gaitflow::copy_store(shared_paper_store(), p);
    return p;
  }();
  return path;
}

}  // namespace gaitflow::test
