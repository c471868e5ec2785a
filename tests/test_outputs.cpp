// Outputs that explain themselves (issue 18): cycle and result names, the tidy CSV export (parsed
// back and compared with the store bit for bit), ingest's report of missing trials, info.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>

#include "engine/config.hpp"
#include "engine/store.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/stages.hpp"
#include "synthetic_store.hpp"
#include "tests_common.hpp"

namespace fs = std::filesystem;
using namespace gaitflow;
using test::slurp;

namespace {

/// A CSV file as its header and rows of cells (RFC 4180 quotes), read back without pandas.
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::size_t col(const std::string& name) const {
    for (std::size_t c = 0; c < header.size(); ++c)
      if (header[c] == name) return c;
    FAIL("no column " << name);
    return 0;
  }
  double num(std::size_t r, const std::string& name) const {
    return std::strtod(rows.at(r).at(col(name)).c_str(), nullptr);
  }
  const std::string& at(std::size_t r, const std::string& name) const { return rows.at(r).at(col(name)); }
};

Csv read_csv(const std::string& path) {
  const std::string text = slurp(path);
  REQUIRE(!text.empty());
  Csv out;
  std::vector<std::string> row;
  std::string cell;
  bool quoted = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') cell += '"', ++i;
      else if (c == '"') quoted = false;
      else cell += c;
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      row.push_back(cell), cell.clear();
    } else if (c == '\n') {
      row.push_back(cell), cell.clear();
      if (out.header.empty()) out.header = row;
      else {
        REQUIRE(row.size() == out.header.size());
        out.rows.push_back(row);
      }
      row.clear();
    } else {
      cell += c;
    }
  }
  return out;
}

std::string only_file(const std::string& dir, const std::string& prefix, const std::string& suffix) {
  std::vector<std::string> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind(prefix, 0) == 0 && n.size() > suffix.size() && n.substr(n.size() - suffix.size()) == suffix)
      found.push_back(e.path().string());
  }
  REQUIRE(found.size() == 1);
  return found[0];
}

}  // namespace

TEST_CASE("Cycles are named by trial, index within the trial and frames", "[outputs][names]") {
  CycleLabels l;
  l.trial = {"35_14", "35_14", "02_01"};
  l.subject = {35, 35, 2};
  l.start = {16, 150, 5};
  l.stop = {150, 292, 131};
  CHECK(cycles_in_trial(l) == std::vector<int>{0, 1, 0});
  CHECK(cycle_name(l, 0) == "35_14 cycle 0 (frames 16\u2013149)");
  CHECK(cycle_name(l, 1) == "35_14 cycle 1 (frames 150\u2013291)");
  CHECK(cycle_name(l, 2) == "02_01 cycle 0 (frames 5\u2013130)");
  CHECK_THROWS(cycle_name(l, 3));
}

TEST_CASE("Results are named by their parameters", "[outputs][names]") {
  IdentifyParams p;
  SyncParams s;
  CHECK(result_name(p, s) == "fullcycle b10 D40 mu0.05 alpha1");
  p.protocol = Protocol::Subseq;
  p.d = 5;
  p.repeats = 5;
  p.covariance = Covariance::Model;
  p.alpha = 0.5;
  s.mu = 0.02;
  CHECK(result_name(p, s) == "subseq b10 D40 mu0.02 alpha0.5 d5 cov-model R5");
  p = IdentifyParams{};
  p.exclude.clear();
  s = SyncParams{};
  s.F = 120;
  CHECK(result_name(p, s, ModelEnds::Splice, {"F"}) == "fullcycle b10 D40 mu0.05 alpha1 F120 splice excl-none");
}

TEST_CASE("export --csv writes tidy tables that round-trip the store", "[outputs][export]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  test::write_styled_store(store, {0.0, 0.6, 1.2}, 4, 0.05, 3, 2);  // subjects 10-12, trials SS_01, SS_02
  REQUIRE(test::run_cli("identify --store " + store + " --exclude '' --b 6 --D 8 --d 6") == 0);
  const std::string dir = tmp / "csv";
  REQUIRE(test::run_cli("export --store " + store + " --csv " + dir) == 0);
  const Store st = Store::open_read(store);
  const CycleLabels labels = read_cycle_labels(st);
  const std::size_t N = labels.trial.size();
  // No file is a dataset dump: every column is named.
  for (const auto& e : fs::directory_iterator(dir)) {
    const Csv c = read_csv(e.path().string());
    INFO(e.path());
    for (const auto& h : c.header) CHECK(!(h.size() > 1 && (h[0] == 'c' || h[0] == 'i') && std::isdigit(h[1])));
  }
  // cycles.csv: trial, cycle within the trial, subject name.
  const Csv cy = read_csv(dir + "/cycles.csv");
  CHECK(cy.header == std::vector<std::string>{"trial", "cycle", "subject", "start", "stop", "frames", "row"});
  REQUIRE(cy.rows.size() == N);
  CHECK(cy.at(0, "trial") == "10_01");
  CHECK(cy.at(1, "cycle") == "1");
  CHECK(cy.at(2, "trial") == "10_02");
  CHECK(cy.at(2, "cycle") == "0");
  CHECK(cy.at(5, "subject") == "11");
  // postures.csv: the 12 limbs x (x, y, z) in store order, every value bit for bit.
  const Csv po = read_csv(dir + "/postures.csv");
  CHECK(po.header.at(4) == "hip_x");
  CHECK(po.header.at(7) == "torso_x");
  CHECK(po.header.back() == "right_forearm_z");
  const RowMatrix data = st.read_rows("/postures/data", kPostureDim);
  REQUIRE(po.rows.size() == static_cast<std::size_t>(data.rows()));
  for (std::size_t r = 0; r < po.rows.size(); ++r)
    for (int j = 0; j < kPostureDim; ++j) REQUIRE(std::strtod(po.rows[r][4 + j].c_str(), nullptr) == data(r, j));
  // The identification: subjects by name, a labelled long confusion with counts and percents.
  const std::string key = st.list("/identify").at(0);
  const IdentifyResult id = read_identify_result(st, key);
  const Csv te = read_csv(dir + "/identify." + key + ".tests.csv");
  REQUIRE(te.rows.size() == id.tests.size());
  std::map<std::string, int> per_true;
  for (std::size_t i = 0; i < te.rows.size(); ++i) {
    CHECK(te.at(i, "true") == subject_name(id.tests[i].true_subject));
    CHECK(te.at(i, "predicted") == subject_name(id.tests[i].predicted));
    CHECK(te.at(i, "trial") == labels.trial[static_cast<std::size_t>(id.tests[i].cycle)]);
    CHECK(te.num(i, "score") == id.tests[i].score);
    per_true[te.at(i, "true")]++;
  }
  const Csv co = read_csv(dir + "/identify." + key + ".confusion.csv");
  CHECK(co.header == std::vector<std::string>{"true", "predicted", "count", "percent"});
  const std::size_t S = id.subjects.size();
  REQUIRE(co.rows.size() == S * S);
  std::map<std::string, double> count_sum;
  for (std::size_t r = 0; r < co.rows.size(); ++r) {
    const std::size_t i = r / S, j = r % S;
    CHECK(co.at(r, "true") == subject_name(id.subjects[i]));
    CHECK(co.at(r, "predicted") == subject_name(id.subjects[j]));
    CHECK(co.num(r, "percent") == id.confusion(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)));
    CHECK(co.num(r, "percent") == Approx(100.0 * co.num(r, "count") / per_true[co.at(r, "true")]));
    count_sum[co.at(r, "true")] += co.num(r, "count");
  }
  for (const auto& [s, n] : per_true) CHECK(count_sum[s] == n);
  const Csv res = read_csv(dir + "/identify_results.csv");
  REQUIRE(res.rows.size() == 1);
  CHECK(res.at(0, "name") == "fullcycle b6 D8 mu0.05 alpha1 d6 excl-none");
  CHECK(res.at(0, "identify_key") == key);
  CHECK(res.num(0, "accuracy") == id.accuracy);
  // The synchronised set: pc1..pcb, per phase, round-tripping.
  const std::string skey = st.list("/sync").at(0);
  const SyncResult sy = read_sync_group(st, skey);
  const Csv sc = read_csv(dir + "/sync." + skey + ".synchronized.csv");
  CHECK(sc.header.at(6) == "pc1");
  CHECK(sc.header.back() == "pc6");
  const int F = sy.params.F, b = sy.params.b;
  std::size_t r = 0;
  for (const auto& [name, set] : sy.sets)
    for (std::size_t n = 0; n < set.cycles.size(); ++n)
      for (int p = 0; p < F; ++p, ++r) {
        REQUIRE(sc.at(r, "set") == name);
        CHECK(sc.num(r, "phase") == p);
        for (int k = 0; k < b; ++k)
          REQUIRE(std::strtod(sc.rows[r][6 + k].c_str(), nullptr) ==
                  set.synchronized(static_cast<Eigen::Index>(n), p * b + k));
      }
  CHECK(r == sc.rows.size());
  // Models: one table of mean, sigma and direction per phase.
  const Csv mo = read_csv(only_file(dir, "models.", "periodic.csv"));
  CHECK(mo.header == std::vector<std::string>{"model", "statistic", "phase", "pc1", "pc2", "pc3", "pc4", "pc5", "pc6"});
  CHECK(mo.rows.size() == 3 * 3 * static_cast<std::size_t>(F));
  // A path inside a group exports that group's tables; unknown paths are usage errors; --raw dumps.
  const std::string one = tmp / "one";
  REQUIRE(test::run_cli("export --store " + store + " --what /cycles/start --csv " + one) == 0);
  CHECK(fs::exists(one + "/cycles.csv"));
  CHECK(test::run_cli("export --store " + store + " --what /nothing --csv " + one) == 2);
  REQUIRE(test::run_cli("export --store " + store + " --what cycles --raw --csv " + one) == 0);
  CHECK(read_csv(one + "/cycles.start.csv").header == std::vector<std::string>{"cycles.start"});
}

TEST_CASE("ingest names every missing trial at once and --skip-missing goes on without them", "[outputs][ingest][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string data = tmp / "data";
  fs::create_directories(data + "/asfamc");
  fs::create_directory_symlink(fs::path(test::data_dir()) / "asfamc" / "02", data + "/asfamc/02");
  const auto& paper = paper_trials();
  std::vector<std::string> missing;
  for (const auto& t : paper)
    if (t.rfind("02_", 0) != 0) missing.push_back(t);
  REQUIRE(missing.size() < paper.size());
  const std::string store = tmp / "p.h5", log = tmp / "log";
  CHECK(test::run_cli("ingest --store " + store + " --data " + data, log) == 3);
  std::string out = slurp(log);
  CHECK(out.find(std::to_string(missing.size()) + " of " + std::to_string(paper.size()) +
                 " trials have no motion file") != std::string::npos);
  for (const auto& t : missing) CHECK(out.find("\n  " + t + ": tried ") != std::string::npos);
  CHECK(out.find(data + "/asfamc/35/35_14.amc") != std::string::npos);
  CHECK(out.find(data + "/bvh/35/35_14.bvh") != std::string::npos);
  CHECK(out.find("--skip-missing") != std::string::npos);
  CHECK(!fs::exists(store));
  // --format bvh names the BVH path only.
  CHECK(test::run_cli("ingest --store " + store + " --data " + data + " --format bvh --trials 02_01,35_14", log) == 3);
  out = slurp(log);
  CHECK(out.find("2 of 2 trials have no bvh file") != std::string::npos);
  CHECK(out.find(".amc") == std::string::npos);
  // --skip-missing: ingests subject 02's trials, says what it skipped and records it.
  REQUIRE(test::run_cli("ingest --store " + store + " --data " + data + " --skip-missing", log) == 0);
  out = slurp(log);
  CHECK(out.find("skipped " + std::to_string(missing.size()) + " trials") != std::string::npos);
  const Store st = Store::open_read(store);
  REQUIRE(st.has_attr("/", kSkippedTrialsAttr));
  const auto skipped = split(st.read_attr_string("/", kSkippedTrialsAttr));
  CHECK(skipped == missing);
  for (const auto& t : st.list("/trials")) CHECK(t.rfind("02_", 0) == 0);
  REQUIRE(test::run_cli("info " + store, log) == 0);
  CHECK(slurp(log).find("trials skipped at ingest (missing files): " + missing.front()) != std::string::npos);
  // Nothing found at all is still an error, with --skip-missing too.
  CHECK(test::run_cli("ingest --store " + store + " --data " + data + " --trials 35_14 --skip-missing", log) == 3);
  CHECK(slurp(log).find("none of the trials was found") != std::string::npos);
}

TEST_CASE("sync, analyze, identify and info name cycles and results", "[outputs][info][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "p.h5", log = tmp / "log";
  copy_store(test::paper_store(), store);
  REQUIRE(test::run_cli("sync --store " + store, log) == 0);
  std::string out = slurp(log);
  const Store st0 = Store::open_read(store);
  const CycleLabels labels = read_cycle_labels(st0);
  const std::string g = "/sync/" + st0.list("/sync").at(0);
  const auto med = st0.read_i64(g + "/cycles").data.at(static_cast<std::size_t>(st0.read_scalar_i64(g + "/median")));
  const std::string name = cycle_name(labels, med);
  CHECK(name.rfind("35_14 cycle 0 (frames 16\u2013", 0) == 0);  // the pattern cycle of the paper set
  CHECK(out.find("median of all: " + name + "\n") != std::string::npos);
  CHECK(out.find(": cycle " + std::to_string(med)) == std::string::npos);
  REQUIRE(test::run_cli("sync --store " + store, log) == 0);  // reused: the same name
  CHECK(slurp(log).find("reused") != std::string::npos);
  CHECK(slurp(log).find("median of all: " + name + "\n") != std::string::npos);
  REQUIRE(test::run_cli("analyze --store " + store + " --cycles 02_01:0,35_14:0 --limbs hip", log) == 0);
  CHECK(slurp(log).find("35_14:0 = " + name) != std::string::npos);
  REQUIRE(test::run_cli("identify --store " + store + " --protocol fullcycle", log) == 0);
  out = slurp(log);
  CHECK(out.find("result fullcycle b10 D40 mu0.05 alpha1, id /identify/fullcycle_a1_d10_pca_global__") !=
        std::string::npos);
  REQUIRE(test::run_cli("info " + store, log) == 0);
  out = slurp(log);
  CHECK(out.find("cycles kept per trial:") != std::string::npos);
  int n0201 = 0;
  for (const auto& t : labels.trial) n0201 += t == "02_01";
  CHECK(out.find("    02_01 " + std::to_string(n0201) + ", 02_02 ") != std::string::npos);
  const Store st = Store::open_read(store);
  const IdentifyResult r = read_identify_result(st, st.list("/identify").at(0));
  char acc[64];
  std::snprintf(acc, sizeof acc, ": accuracy %.1f%%", 100 * r.accuracy);
  CHECK(out.find("fullcycle b10 D40 mu0.05 alpha1" + std::string(acc)) != std::string::npos);
}
