// `gaitflow augment`: N synthetic cycles with the ingest layout, labels kept, unit limb vectors,
// deterministic for a seed, usable by sync/identify/sweep.
#include <cmath>
#include <fstream>
#include <iterator>
#include <map>
#include <set>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "pipelines/augment.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// A cycle of unit limb vectors rotating smoothly (frames 0..n, the last closing it).
RowMatrix unit_cycle(int n) {
  RowMatrix p(n + 1, kPostureDim);
  for (int t = 0; t <= n; ++t)
    for (int l = 0; l < kLimbs; ++l) {
      const double a = 2 * kPi * t / n + 0.4 * l, e = 0.3 * std::sin(2 * kPi * t / n + l);
      p(t, 3 * l) = std::cos(e) * std::cos(a);
      p(t, 3 * l + 1) = std::cos(e) * std::sin(a);
      p(t, 3 * l + 2) = std::sin(e);
    }
  return p;
}

double max_unit_error(const RowMatrix& p) {
  double err = 0;
  for (Eigen::Index t = 0; t < p.rows(); ++t)
    for (int l = 0; l < kLimbs; ++l) err = std::max(err, std::fabs(p.row(t).segment<3>(3 * l).norm() - 1.0));
  return err;
}

}  // namespace

TEST_CASE("augment_cycle: identity without warp and noise, unit vectors, smooth, deterministic", "[augment]") {
  const RowMatrix p = unit_cycle(60);
  const RowMatrix same = augment_cycle(p, 7, 0.0, 0.0, 0.0);
  REQUIRE(same.rows() == p.rows());
  CHECK((same - p).cwiseAbs().maxCoeff() < 1e-14);  // Catmull-Rom at the knots is the frame itself
  const RowMatrix a = augment_cycle(p, 7, 0.3, 0.1, 0.02), b = augment_cycle(p, 7, 0.3, 0.1, 0.02),
                  c = augment_cycle(p, 8, 0.3, 0.1, 0.02);
  CHECK(a == b);
  CHECK((a.rows() != c.rows() || a != c));
  CHECK(max_unit_error(a) < 1e-12);
  CHECK(std::abs(a.rows() - 1 - 60) <= 6);  // tempo 0.1: length within +-10%
  // Smooth: consecutive postures stay close (no jumps from the warp or the noise), the closing
  // posture continues the cycle.
  double step = 0;
  for (Eigen::Index t = 1; t < a.rows(); ++t) step = std::max(step, (a.row(t) - a.row(t - 1)).norm());
  double real_step = 0;
  for (Eigen::Index t = 1; t < p.rows(); ++t) real_step = std::max(real_step, (p.row(t) - p.row(t - 1)).norm());
  CHECK(step < 2.0 * real_step);
  CHECK((a.row(a.rows() - 1) - a.row(0)).norm() < 0.1);
  // The noise changes postures, but only a little.
  const RowMatrix noisy = augment_cycle(p, 7, 0.0, 0.0, 0.01);
  CHECK((noisy - p).cwiseAbs().maxCoeff() > 1e-4);
  CHECK((noisy - p).cwiseAbs().maxCoeff() < 0.1);
}

TEST_CASE("augment writes N cycles with the ingest layout, labels kept, unit vectors, deterministic",
          "[augment][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string out = tmp / "aug.h5", again = tmp / "again.h5", other = tmp / "other.h5";
  const std::string src = test::paper_store();
  REQUIRE(test::run_cli("augment --store " + src + " --cycles 300 --out " + out + " --seed 7 --threads 2") == 0);
  REQUIRE(test::run_cli("augment --store " + src + " --cycles 300 --out " + again + " --seed 7 --threads 1") == 0);
  REQUIRE(test::run_cli("augment --store " + src + " --cycles 300 --out " + other + " --seed 8") == 0);
  const Store in = Store::open_read(src), s = Store::open_read(out), s2 = Store::open_read(again),
              s3 = Store::open_read(other);
  const auto real_subject = in.read_i32("/cycles/subject").data;
  const auto subject = s.read_i32("/cycles/subject").data;
  const auto trial = s.read_strings("/cycles/trial");
  const auto source = s.read_i64("/augment/source_cycle").data;
  REQUIRE(subject.size() == 300);
  REQUIRE(trial.size() == 300);
  REQUIRE(source.size() == 300);
  CHECK(s.read_i64("/cycles/start").data.size() == 300);
  CHECK(s.read_i64("/cycles/stop").data.size() == 300);
  // Labels: each synthetic cycle keeps its source's subject; every real cycle is used 2 or 3 times.
  std::map<std::int64_t, int> uses;
  for (std::size_t i = 0; i < 300; ++i) {
    CHECK(subject[i] == real_subject[static_cast<std::size_t>(source[i])]);
    char name[32];
    std::snprintf(name, sizeof name, "aug_%02d_%06zu", subject[i], i);
    CHECK(trial[i] == name);
    uses[source[i]]++;
  }
  CHECK(uses.size() == real_subject.size());
  for (const auto& [row, n] : uses) CHECK((n == 2 || n == 3));
  CHECK(std::set<int>(subject.begin(), subject.end()) == std::set<int>(real_subject.begin(), real_subject.end()));
  // The ingest layout: offsets match stop - start, unit limb vectors everywhere.
  const RowMatrix data = s.read_matrix("/postures/data"), closing = s.read_matrix("/postures/closing");
  const auto offsets = s.read_i64("/postures/offsets").data;
  const auto start = s.read_i64("/cycles/start").data, stop = s.read_i64("/cycles/stop").data;
  REQUIRE(offsets.size() == 301);
  CHECK(offsets.back() == data.rows());
  for (std::size_t i = 0; i < 300; ++i) CHECK(offsets[i + 1] - offsets[i] == stop[i] - start[i]);
  CHECK(closing.rows() == 300);
  CHECK(max_unit_error(data) < 1e-12);
  CHECK(max_unit_error(closing) < 1e-12);
  CHECK(s.read_attr_string("/postures", "frame") == in.read_attr_string("/postures", "frame"));
  CHECK(s.read_strings("/cycles/discarded/trial").empty());
  // Deterministic for a seed (and any thread count); another seed gives other cycles.
  CHECK(s2.read_matrix("/postures/data") == data);
  CHECK(s2.read_i64("/postures/offsets").data == offsets);
  const RowMatrix d3 = s3.read_matrix("/postures/data");
  CHECK((d3.rows() != data.rows() || d3 != data));
  // The rest of gaitflow works on it.
  CHECK(test::run_cli("info " + out) == 0);
  CHECK(test::run_cli("sync --store " + out + " --scope subject --threads 2") == 0);
  CHECK(test::run_cli("sweep --store " + out + " --grid 'mu=0.05 alpha=1' --protocol kfold --folds 5 --threads 2") ==
        0);
}

TEST_CASE("augment option checks", "[augment][errors]") {
  test::TempDir tmp;
  const std::string missing = tmp / "missing.h5";
  CHECK(test::run_cli("augment --store " + missing + " --cycles 10 --out " + (tmp / "o.h5")) == 4);
  GAITFLOW_REQUIRE_DATA();
  const std::string src = test::paper_store();
  CHECK(test::run_cli("augment --store " + src + " --cycles 0 --out " + (tmp / "o.h5")) == 2);
  CHECK(test::run_cli("augment --store " + src + " --cycles 10 --out " + src) == 2);
  CHECK(test::run_cli("augment --store " + src + " --cycles 10 --warp 1 --out " + (tmp / "o.h5")) == 2);
  CHECK(test::run_cli("augment --store " + src + " --cycles 10 --noise -1 --out " + (tmp / "o.h5")) == 2);
  CHECK_FALSE(std::filesystem::exists(tmp / "o.h5"));
}
