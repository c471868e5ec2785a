// gaitflow as a library: `cmake --install` of this build into a fresh prefix gives headers,
// static libraries, the binary, its scripts and a CMake package; examples/consumer (a separate
// CMake project) finds it with find_package(gaitflow), builds a flow graph of gaitflow's nodes,
// is compiled with its own CPU flags (the package forces no -march=native on it; gaitflow::arch
// pins Eigen's alignment instead, so the Eigen types it shares with the library match), runs its
// checks and writes and reads a store. Internal headers (nodes/detail/) are not installed, and
// MPI (in an MPI build) is a link-only dependency.
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>

#include "tests_common.hpp"

namespace fs = std::filesystem;

namespace {

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

/// The build tree of this test binary: the first parent of the gaitflow binary that holds a
/// CMakeCache.txt.
fs::path build_dir() {
  for (fs::path p = fs::absolute(GAITFLOW_BINARY).parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path())
    if (fs::exists(p / "CMakeCache.txt")) return p;
  return {};
}

/// NAME:TYPE=VALUE entries of a CMakeCache.txt.
std::map<std::string, std::string> read_cache(const fs::path& cache) {
  std::map<std::string, std::string> out;
  std::istringstream in(read_text(cache));
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#' || line[0] == '/') continue;
    const auto colon = line.find(':'), eq = line.find('=');
    if (colon == std::string::npos || eq == std::string::npos || colon > eq) continue;
    out[line.substr(0, colon)] = line.substr(eq + 1);
  }
  return out;
}

int run(const std::string& cmd, const std::string& log) {
  const int rc = std::system((cmd + " >>'" + log + "' 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

}  // namespace

TEST_CASE("cmake --install gives a package that a separate project builds against", "[install]") {
  const fs::path build = build_dir();
  REQUIRE_FALSE(build.empty());
  const auto cache = read_cache(build / "CMakeCache.txt");
  const std::string cmake = cache.count("CMAKE_COMMAND") ? cache.at("CMAKE_COMMAND") : "cmake";
  const bool mpi = cache.count("GAITFLOW_WITH_MPI") && cache.at("GAITFLOW_WITH_MPI") == "ON";
  gaitflow::test::TempDir dir;
  const fs::path prefix = dir.path / "prefix";
  const std::string log = dir / "log.txt";

  REQUIRE(run("'" + cmake + "' --install " + q(build) + " --prefix " + q(prefix), log) == 0);
  INFO(read_text(log));
  for (const char* f :
       {"include/gaitflow/engine/store.hpp", "include/gaitflow/engine/graph.hpp", "include/gaitflow/nodes/dsi.hpp",
        "include/gaitflow/pipelines/sync.hpp", "include/gaitflow/gaitflow/version.hpp", "lib/libgaitflow_engine.a",
        "lib/libgaitflow_nodes.a", "lib/libgaitflow_pipelines.a", "lib/cmake/gaitflow/gaitflowConfig.cmake",
        "lib/cmake/gaitflow/gaitflowConfigVersion.cmake", "lib/cmake/gaitflow/gaitflowTargets.cmake", "bin/gaitflow",
        "share/gaitflow/scripts/plot.py", "share/gaitflow/scripts/report.py"}) {
    INFO(f);
    CHECK(fs::exists(prefix / f));
  }
  for (const char* f : {"include/gaitflow/nodes/detail", "include/gaitflow/nodes/detail/dsi_row_avx512.hpp",
                        "include/gaitflow/nodes/detail/text_lines.hpp", "include/gaitflow/nodes/dsi_row_avx512.hpp",
                        "include/gaitflow/nodes/text_lines.hpp"}) {
    INFO(f << " is internal");
    CHECK_FALSE(fs::exists(prefix / f));
  }
  // The exported targets force no CPU flags on their users (gaitflow::nodes, and what it brings
  // along: gaitflow::engine, gaitflow::arch); gaitflow::arch pins Eigen's alignment instead.
  const std::string targets = read_text(prefix / "lib/cmake/gaitflow/gaitflowTargets.cmake");
  CHECK(targets.find("add_library(gaitflow::engine STATIC IMPORTED)") != std::string::npos);
  CHECK(targets.find("add_library(gaitflow::nodes STATIC IMPORTED)") != std::string::npos);
  CHECK(targets.find("add_library(gaitflow::arch INTERFACE IMPORTED)") != std::string::npos);
  CHECK(targets.find("-march") == std::string::npos);
  CHECK(targets.find("EIGEN_MAX_ALIGN_BYTES=64") != std::string::npos);
  CHECK(targets.find("EIGEN_MAX_STATIC_ALIGN_BYTES=64") != std::string::npos);
  // MPI: link-only (the static engine needs its library), never its include paths or defines.
  CHECK(targets.find("GAITFLOW_WITH_MPI") == std::string::npos);
  std::string without_link_only = targets;
  for (std::size_t at; (at = without_link_only.find("$<LINK_ONLY:MPI::")) != std::string::npos;)
    without_link_only.erase(at, without_link_only.find('>', at) + 1 - at);
  CHECK(without_link_only.find("MPI::") == std::string::npos);
  if (mpi) CHECK(targets.find("$<LINK_ONLY:MPI::MPI_C>") != std::string::npos);
  CHECK(run(q(prefix / "bin/gaitflow") + " --version", log) == 0);

  // A fresh project, configured against the prefix only (no package registry, same compiler).
  const fs::path consumer = dir.path / "consumer-build";
  std::string configure = "'" + cmake + "' -S " + q(fs::path(GAITFLOW_SOURCE_DIR) / "examples/consumer") + " -B " +
                          q(consumer) + " -DCMAKE_PREFIX_PATH=" + q(prefix) +
                          " -DCMAKE_BUILD_TYPE=Release -DCMAKE_FIND_PACKAGE_NO_PACKAGE_REGISTRY=ON";
  if (cache.count("CMAKE_CXX_COMPILER")) configure += " -DCMAKE_CXX_COMPILER='" + cache.at("CMAKE_CXX_COMPILER") + "'";
  if (cache.count("CMAKE_C_COMPILER")) configure += " -DCMAKE_C_COMPILER='" + cache.at("CMAKE_C_COMPILER") + "'";
  const int configured = run(configure, log);
  INFO(read_text(log));
  REQUIRE(configured == 0);
  const auto consumer_cache = read_cache(consumer / "CMakeCache.txt");
  REQUIRE(consumer_cache.count("gaitflow_DIR"));
  CHECK(fs::equivalent(consumer_cache.at("gaitflow_DIR"), prefix / "lib/cmake/gaitflow"));

  const int built = run("'" + cmake + "' --build " + q(consumer) + " -j2", log);
  INFO(read_text(log));
  REQUIRE(built == 0);
  // Its Eigen-using code is compiled with its own flags and the library's Eigen alignment.
  const std::string commands = read_text(consumer / "compile_commands.json");
  CHECK(commands.find("main.cpp") != std::string::npos);
  CHECK(commands.find((prefix / "include/gaitflow").string()) != std::string::npos);
  CHECK(commands.find("-march=native") == std::string::npos);
  CHECK(commands.find("EIGEN_MAX_ALIGN_BYTES=64") != std::string::npos);

  const std::string out = dir / "consumer-out.txt";
  const int rc = run(q(consumer / "gaitflow_consumer") + " " + q(dir.path / "consumer.h5"), out);
  const std::string printed = read_text(out);
  INFO(printed);
  CHECK(rc == 0);
  CHECK(printed.find("consumer: all checks passed") != std::string::npos);
  CHECK(printed.find("FAILED") == std::string::npos);
  CHECK(fs::exists(dir.path / "consumer.h5"));
}
