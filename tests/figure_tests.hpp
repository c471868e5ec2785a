#pragma once
// Helpers shared by the tests of `gaitflow plot` and `gaitflow report` (scripts/plot.py and
// scripts/report.py, run by Debian's python3).
#include <cstdlib>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <sys/file.h>
#include <unistd.h>
#include <vector>

#include "engine/store.hpp"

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

/// `gaitflow paper --no-table` on the CMU data, run once for all the figure tests (test_plot and
/// test_report share it, across processes): the paper store (ingest, syncs, models, the analysis,
/// both identification protocols) with every figure drawn once (by the paper's figure server) into
/// DIR/figures and DIR/report.html. It lives in the build tree (BUILD/test-fixtures/paper) and is
/// made again when the gaitflow binary, scripts/plot.py, scripts/report.py or the data directory
/// changed (their sizes and modification times, in DIR/fixture.key); a lock file keeps two test
/// processes from making it at once. Tests read it and must not change it. Returns DIR.
inline std::filesystem::path paper_figures() {
  namespace fs = std::filesystem;
  static fs::path made;
  if (!made.empty()) return made;
  const fs::path root = fs::path(GAITFLOW_BINARY).parent_path().parent_path() / "test-fixtures";
  fs::create_directories(root);
  std::string key = data_dir() + "\n";
  for (const fs::path p : {fs::path(GAITFLOW_BINARY), fs::path(GAITFLOW_SOURCE_DIR) / "scripts" / "plot.py",
                           fs::path(GAITFLOW_SOURCE_DIR) / "scripts" / "report.py"})
    key += p.string() + " " + std::to_string(fs::file_size(p)) + " " +
           std::to_string(fs::last_write_time(p).time_since_epoch().count()) + "\n";
  const fs::path out = root / "paper";
  const int lock = ::open((root / "paper.lock").c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  REQUIRE(lock >= 0);
  REQUIRE(::flock(lock, LOCK_EX) == 0);
  if (slurp((out / "fixture.key").string()) != key) {
    std::error_code ec;
    fs::remove_all(out, ec);
    fs::create_directories(out);
    const std::string log = (root / "paper.log").string();
    // Every figure's fixed layout is checked as it is drawn (plot.py, layout_problems): one line
    // per PNG in DIR/layout_check.txt, "FILE: ok" or what is clipped or overlaps.
    ::setenv("GAITFLOW_CHECK_LAYOUT", (out / "layout_check.txt").c_str(), 1);
    const int rc = run_cli("paper --no-table --data '" + data_dir() + "' --out '" + out.string() + "'", log);
    ::unsetenv("GAITFLOW_CHECK_LAYOUT");
    INFO(slurp(log));
    if (rc != 0) ::close(lock);
    REQUIRE(rc == 0);
    std::ofstream((out / "fixture.key").string()) << key;
  }
  ::close(lock);  // releases the lock
  return made = out;
}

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

/// Every result key of `store` (/sync, /models, /analysis, /identify, /sweeps members).
inline std::vector<std::string> result_keys(const std::string& store) {
  const Store st = Store::open_read(store);
  std::vector<std::string> keys;
  for (const char* c : {"/sync", "/models", "/analysis", "/angles", "/identify", "/sweeps"})
    if (st.is_group(c))
      for (const auto& k : st.list(c)) keys.push_back(k);
  return keys;
}

/// Checks the figures.json manifest in `dir` (written by plot.py with one field per line): it
/// lists `min_figures` or more figures, each file exists, is non-empty and starts with the magic
/// bytes of `format`; no title, caption or file name holds a store key (only the `key`, `keys`
/// and `footnote` fields may). Returns the manifest's text.
inline std::string check_manifest(const std::filesystem::path& dir, const std::string& format,
                                  const std::vector<std::string>& keys, std::size_t min_figures) {
  const std::string manifest = slurp((dir / "figures.json").string());
  REQUIRE(!manifest.empty());
  std::istringstream in(manifest);
  std::size_t files = 0;
  bool in_keys = false;  // inside the "keys": [ ... ] list (one key per line)
  for (std::string line; std::getline(in, line);) {
    const auto field = line.find_first_not_of(' ');
    if (field == std::string::npos) continue;
    const std::string rest = line.substr(field);
    if (in_keys) {
      in_keys = rest.rfind("]", 0) != 0;
      continue;
    }
    if (rest.rfind("\"keys\": [", 0) == 0) {
      in_keys = rest.find(']') == std::string::npos;
      continue;
    }
    if (rest.rfind("\"key\":", 0) == 0 || rest.rfind("\"footnote\":", 0) == 0) continue;
    for (const auto& k : keys) {
      INFO("manifest line: " << line << "\nkey: " << k);
      CHECK(line.find(k) == std::string::npos);
    }
    if (rest.rfind("\"file\": \"", 0) != 0) continue;
    const std::string name = rest.substr(9, rest.rfind('"') - 9);
    INFO(name);
    CHECK(std::filesystem::path(name).extension() == "." + format);
    const std::string bytes = slurp((dir / name).string());
    REQUIRE(bytes.size() > 2000);
    if (format == "png") CHECK(bytes.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) == 0);
    if (format == "pdf") CHECK(bytes.compare(0, 5, "%PDF-") == 0);
    if (format == "svg") {
      CHECK(bytes.compare(0, 5, "<?xml") == 0);
      CHECK(bytes.find("<svg") != std::string::npos);
      CHECK(bytes.find("</svg>") != std::string::npos);
    }
    ++files;
  }
  CHECK(files >= min_figures);
  return manifest;
}

}  // namespace gaitflow::test
