// Store integrity against other processes and the file system (issue 15): no lost update when
// another process re-ingests the store mid-command, no file written through a symbolic link, a
// full disk is exit 4 with the store intact, a newer store is not replaced without --force.
#include <sys/mount.h>
#include <sys/wait.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

const std::string kSetA = "07_01,07_02,07_03,08_01,08_02,08_03,35_01,35_02,35_03,39_01,39_02,39_03";
const std::string kSetB = "07_01,07_02,08_01,08_02,35_01,35_02";

std::string data_arg() { return " --data '" + test::data_dir() + "'"; }

/// Every result group of the store was computed from the cycles the store holds: its recorded
/// ingest id is the store's, and (re-derived from the data itself) every synchronised set only
/// names rows of /cycles, all of them for scope `all`.
void check_consistent(const std::string& path) {
  const Store s = Store::open_read(path);
  INFO(path);
  const std::string id = s.ingest_id();
  REQUIRE(id == s.compute_ingest_id());  // the stamp is the content's hash
  const std::size_t n = s.read_i32("/cycles/subject").data.size();
  if (s.is_group("/pca")) CHECK(s.stale_reason("/pca").empty());
  for (const char* coll : {"sync", "models", "analysis", "identify", "sweeps"}) {
    const std::string c = std::string("/") + coll;
    if (!s.exists(c)) continue;
    for (const std::string& k : s.list(c)) {
      INFO(c + "/" + k);
      CHECK(s.stale_reason(c + "/" + k).empty());
    }
  }
  if (!s.exists("/sync")) return;
  for (const std::string& k : s.list("/sync")) {
    const std::string g = "/sync/" + k;
    if (s.exists(g + "/cycles")) {  // scope all: every row of /cycles, once
      const auto rows = s.read_i64(g + "/cycles").data;
      CHECK(rows.size() == n);
      for (auto r : rows) CHECK(static_cast<std::size_t>(r) < n);
    } else {  // scope subject: one set per subject, rows of /cycles
      std::size_t total = 0;
      for (const std::string& sub : s.list(g)) {
        if (!s.exists(g + "/" + sub + "/cycles")) continue;
        const auto rows = s.read_i64(g + "/" + sub + "/cycles").data;
        total += rows.size();
        for (auto r : rows) CHECK(static_cast<std::size_t>(r) < n);
      }
      CHECK(total <= n);
    }
  }
}

/// Runs `cmd` in the background with a widened read-to-write window while `ingest` replaces the
/// store's cycles after `ingest_delay` seconds; returns {command rc, ingest rc}.
std::pair<int, int> race(const std::string& cmd, const std::string& ingest, double writer_delay, double ingest_delay,
                         const std::string& dir) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3f", ingest_delay);
  const std::string rc1 = dir + "/rc1", rc2 = dir + "/rc2";
  const std::string sh = "sh -c 'GAITFLOW_TEST_WRITER_DELAY=" + std::to_string(writer_delay) + " " + GAITFLOW_BINARY +
                         " " + cmd + " >" + dir + "/cmd.log 2>&1 & p=$!; sleep " + buf + "; " + GAITFLOW_BINARY + " " +
                         ingest + " >" + dir + "/ingest.log 2>&1; echo $? >" + rc2 + "; wait $p; echo $? >" + rc1 + "'";
  REQUIRE(std::system(sh.c_str()) == 0);
  return {std::stoi(test::slurp(rc1)), std::stoi(test::slurp(rc2))};
}

}  // namespace

TEST_CASE("a command racing a re-ingest never commits results of the old cycles (20 races each)", "[integrity][race]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string base = tmp / "base.h5", store = tmp / "r.h5";
  REQUIRE(test::run_cli("ingest -q --store " + base + data_arg() + " --trials " + kSetA) == 0);
  const std::vector<std::string> commands = {
      "sync --store " + store + " --threads 1",
      "train --store " + store + " --threads 1",
      "identify --store " + store + " --protocol fullcycle --threads 1",
      "analyze --store " + store + " --cycles 07_01:0,08_01:0 --limbs hip,right_thigh --threads 1",
      "sweep --store " + store + " --grid 'mu=0,0.05' --protocol fullcycle --threads 1 -q",
  };
  std::mt19937 rng(15);
  std::uniform_real_distribution<double> when(0.0, 0.35);
  for (const std::string& cmd : commands) {
    int conflicts = 0, clean = 0;
    for (int i = 0; i < 20; ++i) {
      copy_store(base, store);
      const std::string ingest = "ingest -q --store " + store + data_arg() + " --trials " + (i % 2 ? kSetA : kSetB);
      // Half the races open the window wide (the ingest lands between the reads and the write),
      // half leave the timing to chance.
      const auto [rc, ingest_rc] = race(cmd, ingest, i % 2 == 0 ? 0.4 : 0.0, when(rng), tmp.path.string());
      INFO(cmd << " race " << i << ": exit " << rc << "\n" << test::slurp(tmp / "cmd.log"));
      CHECK(ingest_rc == 0);
      CHECK((rc == 0 || rc == 4));
      if (rc == 4) {
        ++conflicts;
        CHECK_THAT(test::slurp(tmp / "cmd.log"), Contains("another process replaced the store's ingested data"));
      } else {
        ++clean;
      }
      check_consistent(store);
    }
    WARN(cmd.substr(0, cmd.find(' ')) << ": " << conflicts << " conflicts (exit 4), " << clean << " clean runs");
    CHECK(conflicts > 0);  // the widened races do hit the window
  }
}

TEST_CASE("info flags result groups not computed from the store's cycles", "[integrity][provenance]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  REQUIRE(test::run_cli("ingest -q --store " + store + data_arg() + " --trials " + kSetB) == 0);
  REQUIRE(test::run_cli("sync -q --store " + store + " --threads 1") == 0);
  check_consistent(store);
  REQUIRE(test::run_cli("info " + store, tmp / "info.log") == 0);
  CHECK_THAT(test::slurp(tmp / "info.log"), !Contains("stale") && !Contains("unknown"));
  {  // what an older gaitflow could leave: cycles replaced under a sync group, a group without provenance
    StoreWriter w(store, "test");
    w.set_attr("/", kIngestIdAttr, std::string("0123456789abcdef"));
    w.create_group("/models/old");
    w.commit();
  }
  const Store s = Store::open_read(store);
  CHECK_THAT(s.stale_reason("/sync/" + s.list("/sync").at(0)), Contains("stale: computed from ingest_id"));
  REQUIRE(test::run_cli("info " + store, tmp / "info.log") == 0);
  const std::string info = test::slurp(tmp / "info.log");
  CHECK_THAT(info, Contains("/sync/b10_") && Contains("[stale: computed from ingest_id"));
}

TEST_CASE("a symbolic link at a temp file name is never followed", "[integrity][symlink]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", victim = tmp / "victim.txt";
  {
    std::FILE* f = std::fopen(victim.c_str(), "w");
    REQUIRE(f);
    std::fputs("precious\n", f);
    std::fclose(f);
  }
  // The names an attacker could predict: the old <store>.tmp.<pid>, and the new prefix.
  fs::create_symlink(victim, store + ".tmp." + std::to_string(::getpid()));
  fs::create_symlink(victim, store + ".lock.tmp");
  {
    StoreWriter w(store, "test", StoreWriter::Mode::Create);
    w.write("/x", std::vector<double>{1, 2});
    CHECK_FALSE(fs::is_symlink(w.temp_path()));
    w.commit();
  }
  CHECK(test::slurp(victim) == "precious\n");
  CHECK_FALSE(fs::is_symlink(store));
  CHECK(Store::open_read(store).read_f64("/x").data == std::vector<double>{1, 2});
  {
    StoreWriter w(store, "test");
    w.write("/y", std::vector<double>{3});
    w.commit();
  }
  CHECK(test::slurp(victim) == "precious\n");
  CHECK_FALSE(fs::is_symlink(store));

  SECTION("the CLI, with a link planted at the pid-named temp file") {
    GAITFLOW_REQUIRE_DATA();
    const std::string s2 = tmp / "sy.h5";
    const std::string sh = "sh -c 'ln -s " + victim + " " + s2 + ".tmp.$$; exec " + GAITFLOW_BINARY +
                           " ingest -q --store " + s2 + data_arg() + " --trials 07_01 >/dev/null 2>&1'";
    CHECK(std::system(sh.c_str()) == 0);
    CHECK(test::slurp(victim) == "precious\n");
    CHECK_FALSE(fs::is_symlink(s2));
  }
  SECTION("a symbolic link at the lock file name is refused, not followed") {
    const std::string s3 = tmp / "l.h5";
    fs::create_symlink(tmp / "elsewhere.txt", s3 + ".lock");
    try {
      StoreWriter w(s3, "test", StoreWriter::Mode::Create);
      FAIL("a linked lock file was accepted");
    } catch (const StoreError& e) {
      CHECK_THAT(e.what(), Contains("is a symbolic link"));
    }
    CHECK_FALSE(fs::exists(tmp / "elsewhere.txt"));
  }
}

TEST_CASE("a store path that is a symbolic link updates the file it points to", "[integrity][symlink]") {
  test::TempDir tmp;
  fs::create_directories(tmp.path / "real");
  const std::string real = tmp / "real/real.h5", link = tmp / "link.h5";
  {
    StoreWriter w(real, "test", StoreWriter::Mode::Create);
    w.write("/x", std::vector<double>{1});
    w.commit();
  }
  fs::create_symlink("real/real.h5", link);  // relative, as `ln -s` makes it
  {
    StoreWriter w(link, "test");
    CHECK(w.target_path() == (tmp.path / "real" / "real.h5").string());
    w.write("/y", std::vector<double>{2});
    w.commit();
  }
  CHECK(fs::is_symlink(link));  // still the link
  CHECK(Store::open_read(real).read_f64("/y").data == std::vector<double>{2});
  CHECK(fs::exists(real + ".lock"));  // the lock is the target's, shared by every name of it
  CHECK_FALSE(fs::exists(link + ".lock"));
  {  // a writer through the link and one through the real name exclude each other
    StoreWriter w(link, "test");
    CHECK_THROWS_WITH(StoreWriter(real, "test"), Contains("another writer of this store is already open"));
  }
  SECTION("a dangling link: the store is created where it points") {
    fs::create_symlink("real/new.h5", tmp / "new.h5");
    StoreWriter w(tmp / "new.h5", "test", StoreWriter::Mode::Create);
    w.commit();
    CHECK(fs::is_symlink(tmp / "new.h5"));
    CHECK(fs::is_regular_file(tmp / "real/new.h5"));
  }
}

TEST_CASE("the temp file gets the store's mode, a failed command leaves no lock beside a directory",
          "[integrity][files]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  {
    StoreWriter w(store, "test", StoreWriter::Mode::Create);
    struct stat st {};
    REQUIRE(::stat(w.temp_path().c_str(), &st) == 0);
    CHECK((st.st_mode & 077) == 0);  // 0600 while it is being written
    w.commit();
  }
  {
    const mode_t mask = ::umask(0);
    ::umask(mask);
    struct stat st {};
    REQUIRE(::stat(store.c_str(), &st) == 0);
    CHECK((st.st_mode & 07777) == (0666 & ~mask));  // a new store: like any new file
  }
  REQUIRE(::chmod(store.c_str(), 0640) == 0);
  {
    StoreWriter w(store, "test");
    w.commit();
  }
  struct stat st {};
  REQUIRE(::stat(store.c_str(), &st) == 0);
  CHECK((st.st_mode & 07777) == 0640);
  fs::create_directories(tmp.path / "dir.h5");
  CHECK_THROWS_WITH(StoreWriter(tmp / "dir.h5", "test"), Contains("is a directory"));
  CHECK_FALSE(fs::exists(tmp / "dir.h5.lock"));
  CHECK_THROWS_WITH(StoreWriter(tmp / "missing/s.h5", "test"), Contains("no such directory"));
  CHECK_FALSE(fs::exists(tmp / "missing"));
}

TEST_CASE("ingest refuses to replace a store of a newer schema_version without --force", "[integrity][schema]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  {
    StoreWriter w(store, "gaitflow 99", StoreWriter::Mode::Create);
    w.set_attr("/", "schema_version", std::int64_t{99});
    w.commit();
  }
  const std::string before = test::slurp(store);
  CHECK(test::run_cli("ingest --store " + store + data_arg() + " --trials 07_01", tmp / "log") == 4);
  CHECK_THAT(test::slurp(tmp / "log"), Contains("newer gaitflow (schema_version 99 > 2)") && Contains("--force"));
  CHECK(test::slurp(store) == before);
  CHECK(test::run_cli("ingest -q --force --store " + store + data_arg() + " --trials 07_01") == 0);
  CHECK(Store::open_read(store).read_attr_i64("/", "schema_version") == 2);
}

TEST_CASE("a full disk is exit 4 with the store intact, no temp file and no crash", "[integrity][disk]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const fs::path mnt = tmp.path / "small";
  fs::create_directories(mnt);
  // A 5 MB tmpfs: needs root (CAP_SYS_ADMIN); CI runs as root.
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=5m") != 0) {
    const std::string why = std::strerror(errno);
    if (std::getenv("CI") && ::geteuid() == 0) FAIL("cannot mount a tmpfs as root under CI: " << why);
    WARN("full-disk test not run: cannot mount a 5 MB tmpfs here (" << why << "; needs root)");
    return;
  }
  struct Unmount {
    std::string dir;
    ~Unmount() { ::umount2(dir.c_str(), MNT_DETACH); }
  } unmount{mnt.string()};
  const std::string store = (mnt / "p.h5").string();
  const auto temps = [&] {
    int n = 0;
    for (const auto& e : fs::directory_iterator(mnt))
      if (e.path().filename().string().find(".tmp.") != std::string::npos) ++n;
    return n;
  };
  SECTION("a paper-set ingest that does not fit") {
    CHECK(test::run_cli("ingest --store " + store + data_arg() + " --trials paper --threads 1", tmp / "log") == 4);
    CHECK_THAT(test::slurp(tmp / "log"), Contains("the disk is full"));
    CHECK_FALSE(fs::exists(store));
    CHECK(temps() == 0);
  }
  SECTION("a sync whose copy of the store, or whose new groups, do not fit") {
    REQUIRE(test::run_cli("ingest -q --store " + store + data_arg() + " --trials " + kSetA) == 0);
    const std::string before = test::slurp(store);
    // Fill the disk to leave `room` bytes: too little for the copy, then too little for the writes.
    for (std::size_t room : {std::size_t{200} << 10, before.size() + (std::size_t{64} << 10)}) {
      {
        const std::string filler = (mnt / "filler").string();
        fs::remove(filler);
        std::FILE* f = std::fopen(filler.c_str(), "w");
        REQUIRE(f);
        std::vector<char> block(1 << 16, 'x');
        while (true) {
          const fs::space_info sp = fs::space(mnt);
          if (sp.available <= room) break;
          const std::size_t n = std::min<std::size_t>(block.size(), sp.available - room);
          if (std::fwrite(block.data(), 1, n, f) != n || std::fflush(f) != 0) break;
        }
        std::fclose(f);
      }
      INFO("room " << room);
      CHECK(test::run_cli("sync --store " + store + " --threads 1", tmp / "log") == 4);
      CHECK_THAT(test::slurp(tmp / "log"), Contains("the disk is full"));
      CHECK(test::slurp(store) == before);
      CHECK(temps() == 0);
    }
  }
}

TEST_CASE("kill -9 between the parts and the root leaves the old store and the next writer removes the orphans",
          "[integrity][parts][kill]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  copy_store(test::paper_store(), store);
  const std::string parts = store + ".parts";
  const auto files = [&] {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(parts)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  };
  const std::string root_before = test::slurp(store);
  const std::vector<std::string> before = files();
  const std::string cmd = "identify --store " + store + " --protocol fullcycle --threads 2";
  // The hook kills the writer after its parts reached the disk, before the root's rename.
  const int rc = std::system(("GAITFLOW_TEST_KILL_BEFORE_ROOT=1 " + std::string(GAITFLOW_BINARY) + " " + cmd +
                               " >/dev/null 2>&1")
                                  .c_str());
  CHECK(((WIFSIGNALED(rc) && WTERMSIG(rc) == SIGKILL) || (WIFEXITED(rc) && WEXITSTATUS(rc) == 128 + SIGKILL)));
  CHECK(test::slurp(store) == root_before);  // the old root, byte for byte
  const std::vector<std::string> killed = files();
  CHECK(killed.size() > before.size());  // the dead writer's parts: unreferenced orphans
  {
    const Store s = Store::open_read(store);
    CHECK(s.read_i32("/cycles/subject").data.size() > 0);
    CHECK_FALSE(s.exists("/identify"));
  }
  // The next writer (under the lock) removes them; every part left is named by the root.
  REQUIRE(test::run_cli(cmd) == 0);
  const std::string root = test::slurp(store);
  for (const std::string& f : files()) {
    INFO(f);
    CHECK(root.find(f) != std::string::npos);
  }
  const Store s = Store::open_read(store);
  CHECK(s.list("/identify").size() == 1);
  check_consistent(store);
}
