// Action models (method.md §8) and model scoring on synthetic sets, and train/analyze/export on the
// paper set.
#include <cmath>
#include <fstream>
#include <random>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/model.hpp"
#include "pipelines/train.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {
constexpr double kPi = 3.14159265358979323846;

/// I cycles of F frames, b dims: a smooth periodic base plus per-cycle noise of size `noise`.
RowMatrix synthetic_set(int I, int F, int b, double noise, unsigned seed = 7) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  RowMatrix X(I, F * b);
  for (int i = 0; i < I; ++i)
    for (int t = 0; t < F; ++t)
      for (int k = 0; k < b; ++k) X(i, t * b + k) = std::sin(2 * kPi * (k + 1) * t / F + k) + noise * n(rng);
  return X;
}
}  // namespace

TEST_CASE("Model mean and sigma match a direct computation", "[model]") {
  const int I = 7, F = 40, b = 3;
  const RowMatrix X = synthetic_set(I, F, b, 0.1);
  ModelOptions opt;
  opt.d = 5;
  const ActionModel m = learn_model(X, F, b, opt);
  REQUIRE(m.mean.rows() == F);
  REQUIRE(m.mean.cols() == b);
  CHECK(m.n_cycles == I);
  for (int t = 0; t < F; t += 3)
    for (int k = 0; k < b; ++k) {
      double s = 0, s2 = 0;
      for (int i = 0; i < I; ++i) s += X(i, t * b + k);
      const double mean = s / I;
      for (int i = 0; i < I; ++i) s2 += (X(i, t * b + k) - mean) * (X(i, t * b + k) - mean);
      CHECK(m.mean(t, k) == Approx(mean).epsilon(1e-12));
      CHECK(m.sigma(t, k) == Approx(std::sqrt(s2 / I)).epsilon(1e-12));  // 1/I normalisation
    }
}

TEST_CASE("Sigma is zero for identical cycles", "[model]") {
  RowMatrix one = synthetic_set(1, 30, 4, 0.0);
  RowMatrix X(5, one.cols());
  for (int i = 0; i < 5; ++i) X.row(i) = one.row(0);
  const ActionModel m = learn_model(X, 30, 4, ModelOptions{});
  CHECK(m.sigma.cwiseAbs().maxCoeff() < 1e-15);  // zero up to the mean's rounding
  CHECK((m.mean - Eigen::Map<const RowMatrix>(one.data(), 30, 4)).cwiseAbs().maxCoeff() < 1e-15);
  // Scoring against a sigma-0 model stays finite (sigma is floored).
  const RowMatrix z = deviation_sigma(m, m.mean);
  CHECK(z.allFinite());
  CHECK(z.cwiseAbs().maxCoeff() < 1e-9);
}

TEST_CASE("Direction vectors have unit norm and follow a known trajectory's tangent", "[model]") {
  // A circle in dims 0,1: X(t) = (cos θ, sin θ, 0), θ = 2πt/F. v_t = (X(t-1) - X(t-d-1))/d is the
  // chord over the previous d steps, parallel to the tangent at the chord's midpoint θ_mid.
  const int F = 100, d = 10;
  RowMatrix X(F, 3);
  for (int t = 0; t < F; ++t) X.row(t) << std::cos(2 * kPi * t / F), std::sin(2 * kPi * t / F), 0.0;
  const RowMatrix V = direction_vectors(X, d);
  for (int t = 0; t < F; ++t) {
    CHECK(V.row(t).norm() == Approx(1.0).epsilon(1e-12));
    const double mid = 2 * kPi * (t - 1 - d / 2.0) / F;
    const Eigen::RowVector3d tangent(-std::sin(mid), std::cos(mid), 0.0);
    CHECK(V.row(t).dot(tangent) == Approx(1.0).epsilon(1e-12));
  }
  // A constant sequence has no direction: zero rows, not NaN.
  const RowMatrix Z = direction_vectors(RowMatrix::Ones(20, 2), 3);
  CHECK(Z.cwiseAbs().maxCoeff() == 0.0);
}

TEST_CASE("A training posture deviates less from the model than the same posture perturbed", "[model]") {
  const int I = 12, F = 50, b = 4;
  const RowMatrix X = synthetic_set(I, F, b, 0.05);
  const ActionModel m = learn_model(X, F, b, ModelOptions{});
  for (int i = 0; i < I; i += 3)
    for (int t = 0; t < F; t += 7) {
      const Eigen::RowVectorXd y = X.row(i).segment(t * b, b);
      Eigen::RowVectorXd yp = y;
      yp[1] += 0.5;
      CHECK(posture_distance(m, y) < posture_distance(m, yp));
    }
  // Whole cycles: a training cycle scores lower per-step Mahalanobis than a perturbed one.
  const RowMatrix c = Eigen::Map<const RowMatrix>(X.row(0).data(), F, b);
  const RowMatrix cp = c.array() + 0.3;
  CHECK(mahalanobis_per_step(m, c).mean() < mahalanobis_per_step(m, cp).mean());
}

TEST_CASE("The splice option removes the jump where the cycle's end meets its start", "[model]") {
  const int F = 60, b = 2;
  RowMatrix X(3, F * b);
  for (int i = 0; i < 3; ++i)
    for (int t = 0; t < F; ++t) {
      X(i, t * b) = std::sin(2 * kPi * t / F) + 0.5 * t / F;  // drifts: not periodic, jump of 0.5
      X(i, t * b + 1) = std::cos(2 * kPi * t / F);
    }
  ModelOptions per, spl;
  spl.ends = ModelEnds::Splice;
  spl.splice_window = 4;
  const ActionModel a = learn_model(X, F, b, per), s = learn_model(X, F, b, spl);
  const double jump_a = std::abs(a.mean(0, 0) - a.mean(F - 1, 0)), jump_s = std::abs(s.mean(0, 0) - s.mean(F - 1, 0));
  CHECK(jump_a > 0.35);
  CHECK(jump_s < 0.2 * jump_a);
  // Away from the junction the mean is unchanged.
  for (int t = 10; t < F - 10; ++t) CHECK(s.mean(t, 0) == a.mean(t, 0));
}

TEST_CASE("Model options are validated", "[model][errors]") {
  ModelOptions o;
  o.d = 0;
  CHECK_THROWS_AS(o.validate(50), UsageError);
  o.d = 50;
  CHECK_THROWS_AS(o.validate(50), UsageError);
  o.d = 10;
  CHECK_NOTHROW(o.validate(50));
}

TEST_CASE("train, analyze and export on the paper set", "[model][analyze][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "p.h5";
  copy_store(test::shared_paper_store(), store);  // ingest's default set
  REQUIRE(test::run_cli("train --store " + store + " --scope subject --D 30") == 0);
  REQUIRE(test::run_cli("analyze --store " + store +
                        " --D 30 --cycles 02_01:0,05_01:0,07_02:0,02_01:0 "
                        "--limbs hip,shoulders,right_arm,right_thigh") == 0);
  const Store s = Store::open_read(store);
  const auto models = s.list("/models");
  REQUIRE(models.size() == 2);  // subject models, and the action model analyze needed
  std::string subj_key, all_key;
  for (const auto& k : models) (s.exists("/models/" + k + "/all") ? all_key : subj_key) = k;
  REQUIRE(!subj_key.empty());
  REQUIRE(!all_key.empty());
  const auto names = s.list("/models/" + subj_key);
  CHECK(names.size() == 12);
  for (const auto& n : names) {
    const std::string g = "/models/" + subj_key + "/" + n;
    const auto F = s.shape(g + "/mean")[0];
    CHECK(s.shape(g + "/mean") == std::vector<hsize_t>{F, 10});
    CHECK(s.shape(g + "/sigma") == std::vector<hsize_t>{F, 10});
    CHECK(s.shape(g + "/direction") == std::vector<hsize_t>{F, 10});
    CHECK(s.read_attr_i64(g, "d") == 10);
    CHECK(s.read_attr_i64(g, "n_cycles") == static_cast<std::int64_t>(s.shape(g + "/cycles")[0]));
    const RowMatrix dir = s.read_matrix(g + "/direction");
    for (Eigen::Index t = 0; t < dir.rows(); ++t) CHECK(dir.row(t).norm() == Approx(1.0).epsilon(1e-9));
  }
  // The analysis: 4 performances, 4 limbs; performance 3 is performance 0 again.
  const auto groups = s.list("/analysis");
  REQUIRE(groups.size() == 1);
  const std::string g = "/analysis/" + groups[0];
  const auto F = s.shape("/models/" + all_key + "/all/mean")[0];
  CHECK(s.shape(g + "/cosines") == std::vector<hsize_t>{4, 4, F, 3});
  CHECK(s.shape(g + "/angles") == std::vector<hsize_t>{6, 4, F});
  CHECK(s.shape(g + "/deviation") == std::vector<hsize_t>{4, F, 10});
  const auto pairs = s.read_i64(g + "/pairs").data;
  const auto angles = s.read_f64(g + "/angles").data;
  const auto cos = s.read_f64(g + "/cosines").data;
  for (std::size_t q = 0; q < 6; ++q) {
    const bool self = pairs[2 * q] == 0 && pairs[2 * q + 1] == 3;
    double mx = 0;
    for (std::size_t i = 0; i < 4 * F; ++i) mx = std::max(mx, angles[q * 4 * F + i]);
    if (self) CHECK(mx < 1e-6);  // a cycle against itself: 0 degrees
    else CHECK(mx > 1.0);        // different people differ somewhere
    CHECK(mx < 90.0);
  }
  for (std::size_t i = 0; i + 2 < cos.size(); i += 3)
    CHECK(std::sqrt(cos[i] * cos[i] + cos[i + 1] * cos[i + 1] + cos[i + 2] * cos[i + 2]) == Approx(1.0).epsilon(1e-12));
  // Raw export to CSV: one file per dataset, with the right number of rows.
  const std::string csv = tmp / "csv";
  REQUIRE(test::run_cli("export --store " + store + " --what cycles --raw --csv " + csv) == 0);
  std::ifstream f(csv + "/cycles.start.csv");
  REQUIRE(f);
  std::size_t lines = 0;
  for (std::string line; std::getline(f, line);) ++lines;
  CHECK(lines == s.shape("/cycles/start")[0] + 1);
  CHECK(test::run_cli("export --store " + store + " --what nothing_here --csv " + csv) == 2);
  CHECK(test::run_cli("analyze --store " + store + " --cycles 02_01:9") == 3);
  CHECK(test::run_cli("analyze --store " + store + " --cycles 02_01:0 --limbs tail") == 2);
}
