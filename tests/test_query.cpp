// Query mode (identify --query) and the main job (gaitflow paper) end to end on real data.
#include <fstream>
#include <iterator>
#include <map>

#include "engine/json.hpp"
#include "engine/store.hpp"
#include "pipelines/openset.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

TEST_CASE("identify --query names the walker of trials that are not in the training set", "[identify][query][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  // Train on the paper set without 07_03, 35_05 and 39_07; query those three (AMC, BVH for 07_03).
  std::string trials;
  for (const char* t : {"02_01", "02_02", "05_01", "07_01", "07_02", "07_06", "08_01", "08_02", "35_01", "35_02",
                        "35_03", "39_01", "39_02", "39_03"})
    trials += std::string(trials.empty() ? "" : ",") + t;
  REQUIRE(test::run_cli("ingest --store " + store + " --data " + test::data_dir() + " --trials " + trials) == 0);
  const fs::path d(test::data_dir());
  const std::string log = tmp / "out.json";
  REQUIRE(test::run_cli("identify --store " + store + " --json --query " + (d / "asfamc/35/35_05.amc").string() + " " +
                            (d / "asfamc/39/39_07.amc").string() + " " + (d / "bvh/07/07_03.bvh").string(),
                        log) == 0);
  const std::string json = slurp(log);
  INFO(json);
  // stdout is the JSON object; stderr (in the same log) warns that 07_03.bvh is not AMC
  REQUIRE(json.find("{\"cycles\": [") != std::string::npos);
  CHECK(json.find("07_03.bvh is BVH but the models were trained on AMC") != std::string::npos);
  CHECK(json.find("\"trial\": \"35_05\", \"predicted\": \"35\"") != std::string::npos);
  CHECK(json.find("\"trial\": \"39_07\", \"predicted\": \"39\"") != std::string::npos);
  CHECK(json.find("\"trial\": \"07_03\", \"predicted\": \"07\"") != std::string::npos);
  CHECK(json.find("\"start\": ") != std::string::npos);
  CHECK(json.find("\"votes\": {") != std::string::npos);
  // --reject-below: a threshold above every score makes every cycle unknown.
  REQUIRE(test::run_cli("identify --store " + store + " --json --reject-below 1e9 --query " +
                            (d / "asfamc/35/35_05.amc").string(),
                        log) == 0);
  const std::string rejected = slurp(log);
  CHECK(rejected.find("\"predicted\": \"unknown\"") != std::string::npos);
  CHECK(rejected.find("\"predicted\": \"35\"") == std::string::npos);
  // A query file that does not exist: data error, nothing written.
  CHECK(test::run_cli("identify --store " + store + " --query " + tmp / "nope.amc") == 3);
  // A query BVH declaring 1e12 frames per second: the loader's input error (it crashed, rc 139).
  std::string fast = slurp((d / "bvh/07/07_03.bvh").string());
  const std::size_t ft = fast.find("Frame Time: ");
  REQUIRE(ft != std::string::npos);
  fast.replace(ft, fast.find('\n', ft) - ft, "Frame Time: 1e-12");
  std::ofstream(tmp / "07_03.bvh", std::ios::binary) << fast;
  CHECK(test::run_cli("identify --store " + store + " --query " + tmp / "07_03.bvh", log) == 2);
  CHECK(slurp(log).find("Frame Time '1e-12'") != std::string::npos);
}

TEST_CASE("gaitflow paper runs the experiments end to end and writes the summary", "[paper][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string out = tmp / "paper";
  REQUIRE(test::run_cli("paper --no-figures --no-table --data " + test::data_dir() + " --out " + out) == 0);
  const std::string md = slurp(out + "/summary.md");
  CHECK(md.find("## Data set") != std::string::npos);
  CHECK(md.find("| all | 67 | 124 |") != std::string::npos);
  CHECK(md.find("Full cycles, leave-one-out") != std::string::npos);
  CHECK(md.find("Subsequences of d = 10 postures") != std::string::npos);
  CHECK(md.find("Per-stage wall time") != std::string::npos);
  const Store s = Store::open_read(out + "/paper.h5");
  // The paper's two runs and, beside each, trial-disjoint, speed-stratified and cross-format
  // (issue 17), in one side-by-side table.
  CHECK(s.list("/identify").size() == 8);
  CHECK(s.is_group("/xformat"));
  CHECK(md.find("## Honest protocols, side by side") != std::string::npos);
  CHECK(md.find("| trial-disjoint, fullcycle | trial |") != std::string::npos);
  CHECK(md.find("| cross-format trial-disjoint, subseq | xformat |") != std::string::npos);
  CHECK(md.find("05 (a single trial (05_01))") != std::string::npos);
  CHECK(s.list("/models").size() == 2);
  CHECK(s.list("/analysis").size() == 1);
  for (const auto& k : s.list("/identify")) {
    const double acc = s.read_scalar_double("/identify/" + k + "/accuracy");
    CHECK(acc > 0.5);  // far above chance (1/11) on the paper set
    CHECK(acc <= 1.0);
    CHECK(s.read_attr_i64("/identify/" + k, "b") == 10);
    CHECK(s.read_attr_i64("/identify/" + k, "d") == 10);
  }
}

TEST_CASE("Open set on the paper set: train calibrates a threshold, identify --query uses it and says why",
          "[identify][query][openset][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "paper.h5";
  copy_store(test::paper_store(), store);
  const fs::path d(test::data_dir());
  const std::string log = tmp / "out.txt";
  REQUIRE(test::run_cli("train --store " + store + " --scope subject", log) == 0);
  CHECK(slurp(log).find("open-set threshold (raw, eer)") != std::string::npos);
  CHECK(slurp(log).find("/openset/fullcycle_a1_d10_model_") != std::string::npos);  // the open-set covariance

  // The evaluation, with two never-enrolled subjects as strangers.
  OpensetOptions o;
  o.store = store;
  o.strangers = {(d / "asfamc/10").string(), (d / "asfamc/32").string(), (d / "asfamc/46").string()};
  o.write = false;
  const OpensetResult r = run_openset(o);
  REQUIRE(r.norms.size() == kScoreNormNames.size());
  CHECK(r.subjects.size() == 12);  // every paper subject with >= 2 cycles
  const OpensetNorm& raw = r.norms.front();
  REQUIRE(raw.norm == ScoreNorm::Raw);
  // Genuine: the 111 cycles (62 trials) of the subjects with >= 2 trials; impostors: all 124 cycles
  // (67 trials) leave-one-subject-out, and the strangers' 4 trials.
  CHECK(raw.cycle.genuine.size() == 111);
  CHECK(raw.trial.genuine.size() == 62);
  CHECK(raw.cycle.loso.size() == 124);
  CHECK(raw.trial.loso.size() == 67);
  CHECK(raw.trial.stranger.size() == 4);
  // Far better than chance, not perfect (the measured EER is 9.0% with the open-set default covariance model, docs/method.md): a broken
  // genuine/impostor split (e.g. the tested trial left in its model) would move it far.
  CHECK(raw.cycle.roc.eer > 0.02);
  CHECK(raw.cycle.roc.eer < 0.25);
  CHECK(raw.cycle.cmc.front() > 0.9);
  for (std::size_t k = 1; k < raw.cycle.cmc.size(); ++k) CHECK(raw.cycle.cmc[k] >= raw.cycle.cmc[k - 1]);
  // The frame normalisation divides by a constant F: the same decisions as raw.
  CHECK(r.norms[1].cycle.roc.eer == Approx(raw.cycle.roc.eer));
  // The threshold stored by train is the training-only one of this evaluation.
  Calibration cal;
  {
    const Store st = Store::open_read(store);
    cal = read_calibration(st, r.key, ScoreNorm::Raw, false);
  }
  REQUIRE(cal.found);
  CHECK(cal.norm == ScoreNorm::Raw);
  CHECK(cal.cycle_threshold == raw.cycle.threshold);
  CHECK(cal.trial_threshold == raw.trial.threshold);
  CHECK(cal.formats == std::vector<std::string>{"amc"});

  // Query: a stranger (46_01), a folder with a file that is not motion and a trial without a
  // full cycle (03_02), and a C3D of an enrolled trial (another format than the training data).
  const std::string q = tmp / "q";
  fs::create_directories(q);
  for (const char* f : {"03.asf", "03_02.amc"}) fs::copy_file(d / "asfamc/03" / f, fs::path(q) / f);
  std::ofstream(q + "/README.txt") << "notes\n";
  const std::string json_log = tmp / "q.json";
  REQUIRE(test::run_cli("identify --store " + store + " --json --query " + (d / "asfamc/46/46_01.amc").string() +
                            " " + q + " " + (d / "c3d/07/07_01.c3d").string(),
                        json_log) == 0);
  const std::string json = slurp(json_log);
  INFO(json);
  CHECK(json.find("warning: ") != std::string::npos);
  CHECK(json.find("07_01.c3d is C3D (joints from the marker set 'anatomical', --markers) but the models were "
                  "trained on AMC") != std::string::npos);
  // Read with the CMU anatomical joint centres (the query default), the C3D of 07_01 is closest to
  // S07's model (with the SPEC's markers as joints, `--markers cmu`, it was S39's: issue 17).
  {
    const std::size_t t = json.find("\"trial\": \"07_01\"", json.find("\"trials\": ["));
    REQUIRE(t != std::string::npos);
    CHECK(json.find("\"best\": \"07\"", t) < json.find("\"trial\": ", t + 1));
  }
  CHECK(json.find("no cross-format threshold is calibrated") != std::string::npos);
  CHECK(json.find("README.txt: not a motion file") != std::string::npos);
  CHECK(json.find("\"trial\": \"03_02\", \"predicted\": \"none\", \"reason\": \"no complete walking cycle found") !=
        std::string::npos);
  CHECK(json.find("\"norm\": \"raw\", \"threshold\": {\"cycle\": ") != std::string::npos);
  CHECK(json.find("\"source\": \"calibrated on the training set") != std::string::npos);
  // Every enrolled subject's score per cycle, and the margin to the second best.
  const std::size_t at = json.find("\"trial\": \"46_01\", \"cycle\": 0");
  REQUIRE(at != std::string::npos);
  const std::size_t sc = json.find("\"scores\": {", at);
  REQUIRE(sc != std::string::npos);
  const std::string scores = json.substr(sc + 11, json.find('}', sc) - sc - 11);  // after "scores": {
  std::vector<double> v;
  for (std::size_t p = scores.find(": "); p != std::string::npos; p = scores.find(": ", p + 1))
    v.push_back(std::stod(scores.substr(p + 2)));
  REQUIRE(v.size() == 12);
  std::sort(v.rbegin(), v.rend());
  const std::size_t mg = json.find("\"margin\": ", at);
  REQUIRE(mg < sc);
  CHECK(std::stod(json.substr(mg + 10)) == Approx(v[0] - v[1]).epsilon(1e-8));
  // The stranger is below the calibrated threshold (its trial statistic is far below: -700 vs -240).
  CHECK(json.find("\"trial\": \"46_01\", \"predicted\": \"unknown\", \"reason\": \"best model") !=
        std::string::npos);
  // --reject-below overrides the calibration.
  REQUIRE(test::run_cli("identify --store " + store + " --json --reject-below -1e9 --query " +
                            (d / "asfamc/46/46_01.amc").string(),
                        json_log) == 0);
  CHECK(slurp(json_log).find("\"source\": \"--reject-below\"") != std::string::npos);
  CHECK(slurp(json_log).find("\"predicted\": \"unknown\"") == std::string::npos);

  // A cross-format threshold from the BVH copies of training trials: a BVH query then uses it.
  REQUIRE(test::run_cli("openset --store " + store + " --cross-format " + (d / "bvh/07").string() + " " +
                            (d / "bvh/08").string(),
                        log) == 0);
  INFO(slurp(log));
  CHECK(slurp(log).find("raw        bvh cycle") != std::string::npos);
  {
    const Store st = Store::open_read(store);
    const Calibration c = read_calibration(st, r.key, ScoreNorm::Raw, false);
    REQUIRE(c.cross.count("bvh") == 1);
    CHECK(c.cross.at("bvh").first != c.cycle_threshold);
  }
  REQUIRE(test::run_cli("identify --store " + store + " --json --query " + (d / "bvh/02/02_01.bvh").string(),
                        json_log) == 0);
  CHECK(slurp(json_log).find("the cross-format threshold calibrated on BVH copies of training trials") !=
        std::string::npos);

  // train --covariance pca (the paper's) calibrates the threshold identify --query --covariance pca
  // reads (its own key); the stranger is still unknown against it.
  REQUIRE(test::run_cli("train --store " + store + " --scope subject --covariance pca", log) == 0);
  INFO(slurp(log));
  CHECK(slurp(log).find("/openset/fullcycle_a1_d10_pca_") != std::string::npos);
  REQUIRE(test::run_cli("identify --store " + store + " --json --covariance pca --query " +
                            (d / "asfamc/46/46_01.amc").string(),
                        json_log) == 0);
  const std::string pca_json = slurp(json_log);
  INFO(pca_json);
  CHECK(pca_json.find("\"source\": \"calibrated on the training set") != std::string::npos);
  CHECK(pca_json.find("/openset/fullcycle_a1_d10_pca_") != std::string::npos);
  CHECK(pca_json.find("\"trial\": \"46_01\", \"predicted\": \"unknown\"") != std::string::npos);
}

namespace {
/// The JSON object of an `identify --query --json` log (stderr's warnings are in the same log).
JsonValue query_json(const std::string& log) {
  const std::string text = slurp(log);
  const std::size_t at = text.find("{\"cycles\": [");
  REQUIRE(at != std::string::npos);
  return parse_json(text.substr(at, text.find('\n', at) - at));
}
std::string str(const JsonValue& v, const char* key) {
  const JsonValue* m = v.get(key);
  REQUIRE(m != nullptr);
  return m->string;
}
}  // namespace

TEST_CASE("identify --query --fusion vote names each query cycle and trial by its windows, accepts on the full cycle",
          "[identify][query][fusion][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "paper.h5";
  copy_store(test::paper_store(), store);
  const fs::path d(test::data_dir());
  // The BVH readings of enrolled paper trials (S02: the subject the full-cycle score misses most).
  const std::string files = " --query " + (d / "bvh/02/02_01.bvh").string() + " " + (d / "bvh/07/07_01.bvh").string() +
                            " " + (d / "bvh/08/08_01.bvh").string();
  const std::string vote = "identify --store " + store + " --json --protocol subseq-all --fusion vote" + files;
  const std::string log1 = tmp / "t1.json", log2 = tmp / "t2.json";
  REQUIRE(test::run_cli(vote + " --threads 1", log1) == 0);
  REQUIRE(test::run_cli(vote + " --threads 2", log2) == 0);
  INFO(slurp(log1));
  const JsonValue q = query_json(log1);
  CHECK(str(q, "fusion") == "vote");
  CHECK(str(q, "accept_on") == "full-cycle statistic");
  CHECK(str(q, "decision").find("named by the vote of the windows of d = 10 postures") != std::string::npos);
  REQUIRE(q.get("threshold")->kind == JsonValue::Kind::Null);  // this store has no calibration: named by the vote
  // Deterministic whatever the thread count: the same bytes.
  {
    const std::string a = slurp(log1), b = slurp(log2);
    CHECK(a.substr(a.find("{\"cycles\"")) == b.substr(b.find("{\"cycles\"")));
  }
  const std::vector<JsonValue>& cycles = q.get("cycles")->items;
  const std::vector<JsonValue>& trials = q.get("trials")->items;
  REQUIRE(trials.size() == 3);
  std::map<std::string, double> cycles_of;
  for (const JsonValue& c : cycles) {
    const JsonValue* w = c.get("windows");
    REQUIRE(w != nullptr);
    // One vote per window: F − d + 1 = 158 windows of the 167 postures.
    CHECK(w->get("count")->number == 158);
    double votes = 0, most = 0;
    std::string most_named;
    for (const auto& [name, n] : w->get("votes")->members) {
      votes += n.number;
      if (n.number > most) most = n.number, most_named = name;
    }
    CHECK(votes == 158);
    CHECK(str(*w, "named") == most_named);      // the vote: the most voted subject
    CHECK(str(c, "predicted") == str(*w, "named"));  // no threshold: named by the vote
    cycles_of[str(c, "trial")] += 1;
  }
  for (const JsonValue& t : trials) {
    const std::string id = str(t, "trial");
    INFO(id);
    const JsonValue* w = t.get("windows");
    REQUIRE(w != nullptr);
    CHECK(w->get("count")->number == 158 * cycles_of[id]);  // every window of the trial's cycles
    CHECK(str(t, "predicted") == id.substr(0, 2));        // the enrolled walker of the trial
    CHECK(str(t, "predicted") == str(*w, "named"));
  }

  // Sum: the largest mean window score names the query.
  REQUIRE(test::run_cli("identify --store " + store + " --json --protocol subseq-all --fusion sum" + files, log1) == 0);
  const JsonValue sum = query_json(log1);
  for (const JsonValue& c : sum.get("cycles")->items) {
    const JsonValue* w = c.get("windows");
    REQUIRE(w != nullptr);
    double best = -1e300;
    std::string named;
    for (const auto& [name, s] : w->get("scores")->members)
      if (s.number > best) best = s.number, named = name;
    CHECK(str(*w, "named") == named);
  }

  // A forced threshold above every full-cycle statistic: unknown whatever the windows' vote.
  REQUIRE(test::run_cli(vote + " --reject-below 1e9", log1) == 0);
  const JsonValue r = query_json(log1);
  for (const JsonValue& c : r.get("cycles")->items) CHECK(str(c, "predicted") == "unknown");
  for (const JsonValue& t : r.get("trials")->items) {
    CHECK(str(t, "predicted") == "unknown");
    CHECK(str(*t.get("windows"), "named") == str(t, "trial").substr(0, 2));  // the vote is still reported
    CHECK(str(t, "reason").find("(raw, full cycles), below the threshold") != std::string::npos);
    CHECK(str(t, "reason").find("the windows' vote names") != std::string::npos);
  }
  // The windows' fusion needs subseq-all; subseq-all alone is no query decision.
  CHECK(test::run_cli("identify --store " + store + " --fusion vote" + files, log1) == 2);
  CHECK(slurp(log1).find("needs --protocol subseq-all") != std::string::npos);
  CHECK(test::run_cli("identify --store " + store + " --protocol subseq-all" + files, log1) == 2);
}
