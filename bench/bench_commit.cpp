// Commit cost of a store (issue 19 item 3), per layout in one run: builds a store of about
// --store-mb MB of synthetic result groups (random float64 datasets, which deflate little, so the
// file is about as large as its content), then times StoreWriter commits that add one result of
// --add-mb MB to it: open the writer (Mode::Update), write the group, commit. Each commit adds a
// new group (/identify/bench_<i>), as a sweep's batch does. Layout `single` (schema_version 1,
// GAITFLOW_STORE_LAYOUT=single) copies the whole store per commit; `parts` (schema_version 2)
// copies the root only (docs/store.md, "Files on disk").
//   build/bench/bench_commit [--store-mb 1024] [--add-mb 1] [--commits 3] [--layouts single,parts]
//                            [--dir DIR] [--json FILE]
// Prints per layout the build of the big store, then per commit its wall time and the store's size.
// The target of issue 19 is < 0.5 s for 1 MB into 1 GB.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <tbb/global_control.h>

#include "bench/bench_json.hpp"
#include "engine/store.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// `n` uniform doubles of seed `seed`.
std::vector<double> random_doubles(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> v(n);
  for (double& x : v) x = u(rng);
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_commit: time of committing a small result into a large store, per layout"};
  double store_mb = 1024, add_mb = 1;
  int commits = 3, threads = 2;
  std::string dir, json;
  std::vector<std::string> layouts{"single", "parts"};
  app.add_option("--store-mb", store_mb, "size of the big store to build (MB of float64 data)")->capture_default_str();
  app.add_option("--add-mb", add_mb, "size of each committed result (MB)")->capture_default_str();
  app.add_option("--commits", commits, "commits to time per layout")->capture_default_str();
  app.add_option("--threads", threads, "threads of the chunk filters")->capture_default_str();
  app.add_option("--layouts", layouts, "single (schema_version 1, GAITFLOW_STORE_LAYOUT=single), parts (2)")
      ->delimiter(',')
      ->check(CLI::IsMember({"single", "parts"}));
  app.add_option("--dir", dir, "directory of the stores (default: a temp directory)");
  app.add_option("--json", json, "also write the results as JSON to FILE");
  CLI11_PARSE(app, argc, argv);
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  if (dir.empty()) dir = (fs::temp_directory_path() / ("gaitflow_bench_commit_" + std::to_string(::getpid()))).string();
  fs::create_directories(dir);
  const std::string producer = "bench_commit";
  std::vector<bench::JsonRow> rows;
  std::printf("%-8s %8s %12s %12s %14s\n", "layout", "commit", "add (MB)", "wall (s)", "store (MB)");
  for (const std::string& layout : layouts) {
    if (layout == "single") ::setenv("GAITFLOW_STORE_LAYOUT", "single", 1);
    else ::unsetenv("GAITFLOW_STORE_LAYOUT");
    const std::string store = (fs::path(dir) / (layout + ".h5")).string();
    // The big store: groups of 64 MiB (one dataset of random doubles each), in one commit.
    const auto t0 = std::chrono::steady_clock::now();
    {
      StoreWriter w(store, producer, StoreWriter::Mode::Create);
      const std::size_t per_group = 8 * 1024 * 1024;  // doubles: 64 MiB
      const auto groups = static_cast<std::size_t>(store_mb * 1e6 / (8.0 * per_group) + 0.5);
      for (std::size_t g = 0; g < std::max<std::size_t>(groups, 1); ++g) {
        const std::string name = "/sync/bench_big_" + std::to_string(g);
        w.create_group(name);
        w.write(name + "/data", random_doubles(per_group, static_cast<unsigned>(g)), {per_group / 1024, 1024});
      }
      w.commit();
    }
    const double build_s = since(t0);
    const std::uintmax_t big = store_disk_bytes(store);
    std::printf("%-8s %8s %12s %12.1f %14.1f   (the big store, built in one commit)\n", layout.c_str(), "build", "",
                build_s, static_cast<double>(big) / 1e6);
    const auto add = static_cast<std::size_t>(add_mb * 1e6 / 8.0);
    for (int i = 0; i < commits; ++i) {
      const std::vector<double> data = random_doubles(add, 1000u + static_cast<unsigned>(i));
      const auto t1 = std::chrono::steady_clock::now();
      {
        StoreWriter w(store, producer);
        const std::string name = "/identify/bench_" + std::to_string(i);
        w.create_group(name);
        w.write(name + "/scores", data, {add});
        w.commit();
      }
      const double s = since(t1);
      const std::uintmax_t now = store_disk_bytes(store);
      std::printf("%-8s %8d %12.2f %12.3f %14.1f\n", layout.c_str(), i, add_mb, s, static_cast<double>(now) / 1e6);
      std::fflush(stdout);
      rows.emplace_back();
      rows.back().set("layout", layout).set("commit", i).set("add_mb", add_mb).set("wall_s", s);
      rows.back().set("store_mb", static_cast<double>(now) / 1e6).set("build_s", build_s);
    }
    std::error_code ec;
    fs::remove(store, ec);
    fs::remove(store + ".lock", ec);
    fs::remove_all(store + ".parts", ec);
  }
  ::unsetenv("GAITFLOW_STORE_LAYOUT");
  if (!json.empty()) {
    bench::JsonRow params;
    params.set("store_mb_data", store_mb).set("add_mb", add_mb).set("threads", threads).set("commits", commits);
    if (!bench::write_bench_json(json, "bench_commit", GAITFLOW_SOURCE_DIR, params, rows, "ok"))
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
  }
  std::error_code ec;
  fs::remove(dir, ec);  // only when empty (a --dir of the caller's keeps its other files)
  return 0;
}
