// The stage graph (engine/stage_graph.hpp) and the plans of the commands (pipelines/stages.hpp):
// planning dedupes shared stages, resolve() reuses what the store holds, the runner runs stages in
// dependency order and concurrently, commits once, and `gaitflow plan` prints the DAG.
#include <atomic>
#include <catch2/catch.hpp>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <thread>

#include "engine/stage_graph.hpp"
#include "engine/store.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/paper.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"
#include "synthetic_store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

/// A tiny store: an empty group /x and an attribute, so stages can be "stored" by path.
std::string tiny_store(const test::TempDir& tmp) {
  const std::string path = tmp / "t.h5";
  StoreWriter w(path, producer_string(), StoreWriter::Mode::Create);
  w.write("/stored/a", std::vector<double>{1.5});
  w.commit();
  return path;
}

/// A stage of family `f` that adds its inputs' values to `add`; stored at /stored/<key> when
/// present there; counts its computations.
Stage number_stage(const std::string& key, std::vector<std::size_t> inputs, double add, std::atomic<int>* computed) {
  Stage s;
  s.family = "number";
  s.key = key;
  s.label = "number " + key;
  s.store_path = "/stored/" + key;
  s.inputs = std::move(inputs);
  s.stored = [key](const Store& st) { return st.exists("/stored/" + key); };
  s.load = [key](const Store& st) { return make_stage_value(st.read_f64("/stored/" + key).data.at(0)); };
  s.compute = [add, computed](const StageContext& c) {
    double v = add;
    for (std::size_t k = 0; k < c.inputs.size(); ++k) v += c.input<double>(k);
    if (computed) ++*computed;
    return make_stage_value(v);
  };
  s.write = [key](StoreWriter& w, const StageValue& v) {
    if (w.exists("/stored/" + key)) w.remove("/stored/" + key);
    w.write("/stored/" + key, std::vector<double>{value_as<double>(v)});
  };
  s.cost = 1.0;
  return s;
}

}  // namespace

TEST_CASE("stage plan: shared stages are planned once, stored ones reused, forced ones computed", "[stages]") {
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  std::atomic<int> computed{0};
  StagePlan plan;
  const auto a = plan.add(number_stage("a", {}, 10, &computed));  // stored: 1.5
  const auto b = plan.add(number_stage("b", {a}, 1, &computed));
  const auto c = plan.add(number_stage("c", {a}, 2, &computed));
  const auto d = plan.add(number_stage("d", {b, c}, 0, &computed));
  const auto unused = plan.add(number_stage("u", {}, 0, &computed));
  CHECK(plan.add(number_stage("b", {a}, 99, &computed)) == b);  // same key: the same stage
  CHECK(plan.size() == 5);
  plan.target(d);
  {
    const Store st = Store::open_read(store);
    plan.resolve(st);
  }
  CHECK(plan.status(a) == StageStatus::Reuse);
  CHECK(plan.status(b) == StageStatus::Compute);
  CHECK(plan.status(c) == StageStatus::Compute);
  CHECK(plan.status(d) == StageStatus::Compute);
  CHECK(plan.status(unused) == StageStatus::Unneeded);
  CHECK(plan.counts().at("number") == std::make_pair(std::size_t{3}, std::size_t{1}));
  CHECK(plan.compute_cost() == 3.0);

  const std::string text = plan.text();
  CHECK(text.find("4 stages, 3 to compute, 1 reused") != std::string::npos);
  CHECK(text.find("number d") != std::string::npos);
  CHECK(text.find("<- 2,3") != std::string::npos);  // d's inputs, by their shown numbers
  CHECK(text.find("number u") == std::string::npos);
  const std::string dot = plan.dot("t");
  CHECK(dot.find("digraph") == 0);
  CHECK(dot.find("s0 -> s1;") != std::string::npos);
  CHECK(dot.find("s1 -> s3;") != std::string::npos);
  CHECK(dot.find("s4") == std::string::npos);

  StageRunOptions ro;
  ro.threads = 2;
  ro.producer = producer_string();
  StageRunner run(plan, store, ro);
  run.run();
  CHECK(computed == 3);
  CHECK(run.get<double>(d) == Approx((1.5 + 1) + (1.5 + 2)));
  CHECK(run.pending() == 3);
  run.commit();
  CHECK(run.pending() == 0);
  run.run();  // nothing left to run
  CHECK(computed == 3);
  {
    const Store st = Store::open_read(store);
    CHECK(st.read_f64("/stored/d").data.at(0) == Approx(6.0));
    CHECK(st.read_f64("/stored/b").data.at(0) == Approx(2.5));
  }

  // Against the committed store everything is stored; a forced target is computed anyway.
  StagePlan again;
  const auto a2 = again.add(number_stage("a", {}, 10, &computed));
  const auto b2 = again.add(number_stage("b", {a2}, 1, &computed));
  const auto d2 = again.add(number_stage("d", {b2}, 0, &computed));
  again.target(d2, true);
  {
    const Store st = Store::open_read(store);
    again.resolve(st);
  }
  CHECK(again.status(d2) == StageStatus::Compute);
  CHECK(again.status(b2) == StageStatus::Reuse);
  CHECK(again.status(a2) == StageStatus::Unneeded);
}

TEST_CASE("stage runner: a background commit writes while the next run computes, and a failed one stays pending", "[stages]") {
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  std::atomic<int> computed{0};
  StagePlan plan;
  const auto a = plan.add(number_stage("a", {}, 10, &computed));  // stored: 1.5
  const auto b = plan.add(number_stage("b", {a}, 1, &computed));
  const auto c = plan.add(number_stage("c", {a}, 2, &computed));
  Stage bad = number_stage("e", {}, 7, &computed);
  auto fail = std::make_shared<std::atomic<bool>>(true);
  const auto write_e = bad.write;
  bad.write = [fail, write_e](StoreWriter& w, const StageValue& v) {
    if (fail->exchange(false)) throw StoreError("t.h5: a write that fails once");
    write_e(w, v);
  };
  const auto e = plan.add(std::move(bad));
  for (auto t : {b, c, e}) plan.target(t);
  {
    const Store st = Store::open_read(store);
    plan.resolve(st);
  }
  StageRunOptions ro;
  ro.threads = 2;
  ro.producer = producer_string();
  StageRunner run(plan, store, ro);
  run.run({b});
  CHECK(run.pending() == 1);
  run.commit_async();
  CHECK(run.committing());
  CHECK(run.pending() == 0);
  run.run({c});  // reads a from the store: waits for the writer, never beside it
  CHECK(run.get<double>(c) == Approx(3.5));
  CHECK(run.get<double>(b) == Approx(2.5));  // held while it was written
  CHECK(run.wait_commit() >= 0);
  CHECK_FALSE(run.committing());
  CHECK(run.pending() == 1);  // c
  {
    const Store st = Store::open_read(store);
    CHECK(st.read_f64("/stored/b").data.at(0) == Approx(2.5));
    CHECK_FALSE(st.exists("/stored/c"));
  }
  run.run({e});
  run.commit_async();  // c and e: e's write throws, nothing is written
  CHECK_THROWS_AS(run.wait_commit(), StoreError);
  CHECK(run.pending() == 2);  // pending again
  {
    const Store st = Store::open_read(store);
    CHECK_FALSE(st.exists("/stored/c"));
  }
  run.commit();
  CHECK(run.pending() == 0);
  const Store st = Store::open_read(store);
  CHECK(st.read_f64("/stored/c").data.at(0) == Approx(3.5));
  CHECK(st.read_f64("/stored/e").data.at(0) == Approx(7.0));
  CHECK(computed == 3);
}

TEST_CASE("stage runner: independent stages run concurrently, inputs before consumers", "[stages]") {
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  std::atomic<int> running{0}, most{0};
  auto slow = [&](const std::string& key, std::vector<std::size_t> in) {
    Stage s = number_stage(key, std::move(in), 1, nullptr);
    s.stored = nullptr;
    s.write = nullptr;
    s.compute = [&running, &most](const StageContext& c) {
      const int now = ++running;
      int m = most.load();
      while (now > m && !most.compare_exchange_weak(m, now)) {}
      std::this_thread::sleep_for(std::chrono::milliseconds(150));
      double v = 1;
      for (std::size_t k = 0; k < c.inputs.size(); ++k) v += c.input<double>(k);
      --running;
      return make_stage_value(v);
    };
    return s;
  };
  StagePlan plan;
  const auto x = plan.add(slow("x", {}));
  const auto y = plan.add(slow("y", {}));
  const auto z = plan.add(slow("z", {x, y}));
  plan.target(z);
  {
    const Store st = Store::open_read(store);
    plan.resolve(st);
  }
  StageRunOptions ro;
  ro.threads = 2;
  std::vector<std::size_t> order;
  ro.on_stage = [&order](std::size_t i, StageStatus, double) { order.push_back(i); };
  StageRunner run(plan, store, ro);
  run.run();
  CHECK(run.get<double>(z) == 3.0);
  REQUIRE(order.size() == 3);
  CHECK(order.back() == z);
  if (std::thread::hardware_concurrency() >= 2) CHECK(most.load() == 2);  // x and y together
  CHECK(run.pending() == 0);                                              // nothing to write
}

TEST_CASE("stage runner: a held stage is taken without waiting for another stage's store read", "[stages]") {
  // A sweep's start: the labels (held in memory since planning) waited behind the training set's
  // read for the store's lock, and the thread that took them could not help with that read.
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  std::atomic<bool> held_taken{false};
  StagePlan plan;
  Stage slow = number_stage("a", {}, 0, nullptr);  // stored: read under the store's lock
  slow.load = [&held_taken](const Store& st) {
    // Holds the lock until the held stage has been taken (or 10 s: then the runner made it wait).
    for (int k = 0; k < 10000 && !held_taken.load(); ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    return make_stage_value(st.read_f64("/stored/a").data.at(0) + (held_taken.load() ? 0.0 : 100.0));
  };
  Stage held;
  held.family = held.key = held.label = "held";
  held.stored = [](const Store&) { return true; };
  held.held = [&held_taken] {
    held_taken = true;
    return make_stage_value(2.5);
  };  // no `load`: the runner must not call it
  const auto a = plan.add(std::move(slow));
  const auto h = plan.add(std::move(held));
  plan.target(a);
  plan.target(h);
  {
    const Store st = Store::open_read(store);
    plan.resolve(st);
  }
  REQUIRE(plan.status(h) == StageStatus::Reuse);
  StageRunOptions ro;
  ro.threads = 2;
  StageRunner run(plan, store, ro);
  run.run();
  CHECK(run.get<double>(h) == 2.5);
  if (std::thread::hardware_concurrency() >= 2) CHECK(run.get<double>(a) == 1.5);  // read while h was taken
}

TEST_CASE("stage runner: an adopted reader serves the run's loads, another store's is refused", "[stages]") {
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  StagePlan plan;
  const auto a = plan.add(number_stage("a", {}, 0, nullptr));
  plan.target(a);
  auto planned = std::make_unique<Store>(Store::open_read(store));
  plan.resolve(*planned);
  REQUIRE(plan.status(a) == StageStatus::Reuse);
  StageRunOptions ro;
  ro.threads = 1;
  StageRunner run(plan, store, ro);
  const Store* adopted = planned.get();
  run.adopt_reader(std::move(planned));
  CHECK(&run.reader() == adopted);  // not opened again
  run.run();
  CHECK(run.get<double>(a) == 1.5);
  const std::string other = tmp / "other.h5";
  copy_store(store, other);
  CHECK_THROWS_AS(run.adopt_reader(std::make_unique<Store>(Store::open_read(other))), std::logic_error);
  run.adopt_reader(nullptr);  // nothing to adopt: the reader stays
  CHECK(&run.reader() == adopted);
}

TEST_CASE("stage plan: a deferred cost is evaluated when a cost is asked for", "[stages]") {
  test::TempDir tmp;
  const std::string store = tiny_store(tmp);
  StagePlan plan;
  std::atomic<int> asked{0};
  Stage d = number_stage("b", {}, 1, nullptr);  // not stored: computed
  d.cost = 0;
  d.deferred_cost = [&asked] {
    ++asked;
    return 2.5;
  };
  const auto i = plan.add(std::move(d));
  const auto j = plan.add(number_stage("c", {i}, 1, nullptr));  // cost 1.0, set now
  plan.target(j);
  {
    const Store st = Store::open_read(store);
    plan.resolve(st);
  }
  CHECK(asked == 0);  // planning and resolving never ask
  CHECK(plan.cost(i) == 2.5);
  CHECK(plan.cost(j) == 1.0);
  CHECK(plan.compute_cost() == 3.5);
  CHECK(plan.text().find("~") != std::string::npos);
  CHECK(asked >= 2);
}

TEST_CASE("identify plans its syncs, space and models once and commits them with the result", "[stages][identify]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  test::write_styled_store(store, {0.0, 0.5, 1.0}, 4, 0.1, 3, 1);
  IdentifyOptions o;
  o.store = store;
  o.sync.b = 6;
  o.sync.D = 8;
  o.params.d = 6;
  o.params.exclude = {};
  o.params.covariance = Covariance::Action;
  {
    const IdentifyJob job = plan_identify_job(o);
    const auto counts = job.plan->counts();
    CHECK(counts.at("sync").first == 2);      // scope subject and scope all
    CHECK(counts.at("resample").first == 1);  // shared by both syncs
    CHECK(counts.at("pca").first == 1);
    CHECK(counts.at("models").first == 1);
    CHECK(counts.at("identify").first == 1);
  }
  const IdentifyResult r = run_identify(o);
  const Store st = Store::open_read(store);
  CHECK(st.exists("/identify/" + r.key));
  CHECK(st.exists("/sync/" + r.sync_key));
  const IdentifyResult back = read_identify_result(st, r.key);
  REQUIRE(back.tests.size() == r.tests.size());
  for (std::size_t i = 0; i < r.tests.size(); ++i) {
    CHECK(back.tests[i].predicted == r.tests[i].predicted);
    CHECK(back.tests[i].score == r.tests[i].score);
  }
  CHECK(back.accuracy == r.accuracy);
  CHECK(back.params.covariance == Covariance::Action);
  // Everything but the (always recomputed) result is reused now.
  const IdentifyJob again = plan_identify_job(o);
  const auto c = again.plan->counts();
  CHECK(c.at("sync").first == 0);  // the space is in memory only: it reads both stored syncs
  CHECK(c.at("sync").second == 2);
  CHECK(c.at("identify").first == 1);
  CHECK(c.at("models").second == 1);
}

TEST_CASE("identify keys name the models' ends when they are not periodic", "[stages][identify]") {
  IdentifyParams p;
  ModelOptions m;
  CHECK(identify_key("k", p, m) == identify_key("k", p));
  m.ends = ModelEnds::Splice;
  CHECK(identify_key("k", p, m) != identify_key("k", p));
  CHECK(identify_key("k", p, m).find("_splice5__k") != std::string::npos);
}

TEST_CASE("gaitflow plan: text and Graphviz DOT of a command's stages", "[stages][cli]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", log = tmp / "log";
  test::write_styled_store(store, {0.0, 0.5, 1.0}, 4, 0.1, 3, 1);
  const std::string args = " --store " + store + " --b 6 --D 8 --d 6 --exclude ''";
  REQUIRE(test::run_cli("plan identify" + args + " --protocol subseq", log) == 0);
  std::string out = test::slurp(log);
  CHECK(out.find("plan: ") != std::string::npos);
  CHECK(out.find("identify subseq_") != std::string::npos);
  CHECK(out.find("sync b6_") != std::string::npos);
  CHECK(out.find("compute") != std::string::npos);
  {
    const Store st = Store::open_read(store);
    CHECK_FALSE(st.exists("/sync"));  // a plan computes and writes nothing
  }
  REQUIRE(test::run_cli("identify --plan --dot" + args, log) == 0);
  out = test::slurp(log);
  CHECK(out.find("digraph") != std::string::npos);
  CHECK(out.find(" -> ") != std::string::npos);
  if (std::system("command -v dot >/dev/null 2>&1") == 0 || std::getenv("CI")) {
    const std::string dotfile = tmp / "p.dot", png = tmp / "p.png";
    REQUIRE(test::run_cli("plan identify --dot" + args, dotfile) == 0);
    REQUIRE(std::system(("dot -Tpng " + dotfile + " -o " + png).c_str()) == 0);
    CHECK(std::filesystem::file_size(png) > 1000);
  }
  // After a run, the same plan reuses what was stored.
  REQUIRE(test::run_cli("identify" + args, log) == 0);
  REQUIRE(test::run_cli("plan identify" + args, log) == 0);
  out = test::slurp(log);
  CHECK(out.find("reuse") != std::string::npos);
  // Sweeps print the union of their points' stages.
  REQUIRE(test::run_cli("sweep --plan --exclude '' --store " + store + " --grid 'b=6 D=8 d=6 mu=0.02,0.1 alpha=0,1'",
                        log) == 0);
  out = test::slurp(log);
  CHECK(out.find("sweep: 4 points: 4 to compute") != std::string::npos);
  CHECK(out.find("sync b6_mu0.02_") != std::string::npos);
  CHECK(out.find("sync b6_mu0.1_") != std::string::npos);
  CHECK(out.find("(target)") != std::string::npos);
  // Misuse.
  CHECK(test::run_cli("plan", log) == 2);
  CHECK(test::run_cli("plan info " + store, log) == 2);
  CHECK(test::run_cli("identify --dot" + args, log) == 2);
}
