// method.md §4: PCA space Ω (nodes/pca.hpp).
#include <Eigen/Core>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/errors.hpp"
#include "nodes/pca.hpp"
#include "tests_common.hpp"

using gaitflow::DataError;
using gaitflow::fit_pca;
using gaitflow::Pca;
using gaitflow::RowMatrix;
using gaitflow::UsageError;

namespace {

constexpr int kD = gaitflow::kPostureDim;

RowMatrix gaussian(Eigen::Index rows, Eigen::Index cols, std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0.0, 1.0);
  RowMatrix M(rows, cols);
  for (Eigen::Index r = 0; r < rows; ++r)
    for (Eigen::Index c = 0; c < cols; ++c) M(r, c) = n01(rng);
  return M;
}

/// P postures in 36-D: mean + 3 random directions with coefficient scales 5, 2, 1, plus optional
/// isotropic noise of standard deviation `noise`.
RowMatrix low_rank(int P, double noise, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  RowMatrix dirs = gaussian(3, kD, rng);
  RowMatrix coef = gaussian(P, 3, rng);
  coef.col(0) *= 5.0;
  coef.col(1) *= 2.0;
  Eigen::RowVectorXd mean = gaussian(1, kD, rng);
  RowMatrix X = coef * dirs;
  X.rowwise() += mean;
  if (noise > 0) X += noise * gaussian(P, kD, rng);
  return X;
}

/// Full-rank postures with a well-separated spectrum: Z · diag(s) · Q^T + mean, Q orthogonal,
/// s_k = 3 − 0.07 k, so every eigenvalue is simple and every eigenvector is well defined.
RowMatrix full_rank(int P, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  RowMatrix G = gaussian(kD, kD, rng);
  Eigen::MatrixXd Q = Eigen::HouseholderQR<Eigen::MatrixXd>(G).householderQ();
  Eigen::VectorXd s(kD);
  for (int k = 0; k < kD; ++k) s(k) = 3.0 - 0.07 * k;
  RowMatrix X = gaussian(P, kD, rng) * s.asDiagonal() * Q.transpose();
  X.rowwise() += Eigen::RowVectorXd(gaussian(1, kD, rng));
  return X;
}

/// The 1/P covariance computed the textbook way (for checking the fit against).
Eigen::MatrixXd covariance(const RowMatrix& X) {
  Eigen::RowVectorXd m = X.colwise().mean();
  RowMatrix Xc = X.rowwise() - m;
  return (Xc.transpose() * Xc) / static_cast<double>(X.rows());
}

double max_abs(const Eigen::Ref<const Eigen::MatrixXd>& A) { return A.cwiseAbs().maxCoeff(); }

/// The sign convention: the largest-magnitude component (first on ties) is positive.
bool sign_convention_holds(const RowMatrix& components) {
  for (Eigen::Index i = 0; i < components.rows(); ++i) {
    Eigen::Index arg = 0;
    for (Eigen::Index j = 1; j < components.cols(); ++j)
      if (std::abs(components(i, j)) > std::abs(components(i, arg))) arg = j;
    if (!(components(i, arg) > 0)) return false;
  }
  return true;
}

template <class F>
std::string message_of(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace

TEST_CASE("PCA of noise-free rank-3 data", "[pca]") {
  const RowMatrix X = low_rank(500, 0.0, 1);
  const Pca pca = fit_pca(X);

  REQUIRE(pca.dim() == kD);
  REQUIRE(pca.samples == 500);
  REQUIRE(pca.components.rows() == kD);
  REQUIRE(pca.components.cols() == kD);
  REQUIRE(pca.eigenvalues.size() == kD);
  REQUIRE(pca.explained_variance_ratio.size() == kD);

  SECTION("mean equals the column means") { CHECK(max_abs(pca.mean - X.colwise().mean().transpose()) < 1e-12); }
  SECTION("three components explain everything") {
    CHECK(pca.explained_variance_ratio.head(3).sum() > 1.0 - 1e-9);
    CHECK(pca.explained_variance(3) > 1.0 - 1e-9);
    CHECK(pca.explained_variance(2) < 1.0 - 1e-3);  // the third direction is really needed
    CHECK(pca.explained_variance(0) == 0.0);
    CHECK(std::abs(pca.explained_variance_ratio.sum() - 1.0) < 1e-12);
    CHECK(std::abs(pca.explained_variance(kD) - 1.0) < 1e-12);
    CHECK(pca.eigenvalues.tail(kD - 3).maxCoeff() < 1e-12 * pca.eigenvalues(0));
  }
  SECTION("eigenvalues are sorted descending and clamped at zero") {
    for (int i = 1; i < kD; ++i) CHECK(pca.eigenvalues(i - 1) >= pca.eigenvalues(i));
    // 33 eigenvalues are zero up to round-off; without clamping some come out slightly negative.
    CHECK(pca.eigenvalues.minCoeff() >= 0.0);
    CHECK(pca.explained_variance_ratio.minCoeff() >= 0.0);
  }
  SECTION("components are orthonormal") {
    const Eigen::MatrixXd G = pca.components * pca.components.transpose();
    CHECK(max_abs(G - Eigen::MatrixXd::Identity(kD, kD)) < 1e-12);
  }
  SECTION("eigenpairs of the 1/P covariance") {
    const Eigen::MatrixXd C = covariance(X);
    CHECK(std::abs(pca.eigenvalues.sum() - C.trace()) < 1e-10 * C.trace());
    for (int i = 0; i < 3; ++i) {
      const Eigen::VectorXd e = pca.components.row(i).transpose();
      CHECK(max_abs(C * e - pca.eigenvalues(i) * e) < 1e-10 * pca.eigenvalues(0));
    }
  }
  SECTION("projection to 3 dimensions and reconstruction give the data back") {
    const RowMatrix Y = pca.project(X, 3);
    REQUIRE(Y.rows() == 500);
    REQUIRE(Y.cols() == 3);
    CHECK(max_abs(pca.reconstruct(Y) - X) < 1e-9);
    // Two dimensions are not enough.
    CHECK(max_abs(pca.reconstruct(pca.project(X, 2)) - X) > 1e-2);
    // Projected coordinates are centred, uncorrelated, with variances = eigenvalues.
    const Eigen::MatrixXd CY = covariance(Y);
    CHECK(max_abs(CY - Eigen::MatrixXd(pca.eigenvalues.head(3).asDiagonal())) < 1e-10 * pca.eigenvalues(0));
    CHECK(max_abs(Y.colwise().mean()) < 1e-10);
  }
  SECTION("project follows method.md §4: psi~ = [e_1..e_b]^T (psi - mean)") {
    const RowMatrix Y = pca.project(X, 5);
    for (int r : {0, 17, 499})
      for (int i = 0; i < 5; ++i) {
        double dot = 0;
        for (int j = 0; j < kD; ++j) dot += pca.components(i, j) * (X(r, j) - pca.mean(j));
        CHECK(std::abs(Y(r, i) - dot) < 1e-12);
      }
  }
}

TEST_CASE("PCA with a little noise", "[pca]") {
  const RowMatrix X = low_rank(500, 1e-4, 2);
  const Pca pca = fit_pca(X);
  const double r3 = pca.explained_variance(3);
  CHECK(r3 > 1.0 - 1e-6);
  CHECK(r3 < 1.0);  // the noise is seen
  CHECK(max_abs(pca.reconstruct(pca.project(X, 3)) - X) < 1e-3);
  CHECK(max_abs(pca.reconstruct(pca.project(X, kD)) - X) < 1e-12);
}

TEST_CASE("PCA sign convention makes the fit reproducible", "[pca][determinism]") {
  const RowMatrix X = full_rank(400, 3);
  const Pca a = fit_pca(X);
  REQUIRE(sign_convention_holds(a.components));

  SECTION("fitting twice gives identical results") {
    const Pca b = fit_pca(X);
    CHECK(b.components == a.components);
    CHECK(b.eigenvalues == a.eigenvalues);
    CHECK(b.mean == a.mean);
  }
  SECTION("shuffled rows give the same space") {
    std::vector<int> order(static_cast<std::size_t>(X.rows()));
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), std::mt19937_64(99));
    RowMatrix Xs(X.rows(), X.cols());
    for (Eigen::Index r = 0; r < X.rows(); ++r) Xs.row(r) = X.row(order[static_cast<std::size_t>(r)]);
    const Pca b = fit_pca(Xs);
    CHECK(sign_convention_holds(b.components));
    CHECK(max_abs(b.components - a.components) < 1e-9);
    CHECK(max_abs(b.eigenvalues - a.eigenvalues) < 1e-12 * a.eigenvalues(0));
    CHECK(max_abs(b.mean - a.mean) < 1e-12);
  }
  SECTION("permuted columns give the permuted components (same signs)") {
    // The solver sees a differently ordered matrix and may return other signs; the convention
    // must map them back to the same vectors.
    std::vector<int> perm(kD);
    std::iota(perm.begin(), perm.end(), 0);
    std::reverse(perm.begin(), perm.end());
    std::rotate(perm.begin(), perm.begin() + 7, perm.end());
    RowMatrix Xp(X.rows(), kD);
    for (int j = 0; j < kD; ++j) Xp.col(j) = X.col(perm[static_cast<std::size_t>(j)]);
    const Pca b = fit_pca(Xp);
    CHECK(sign_convention_holds(b.components));
    RowMatrix back(kD, kD);
    for (int j = 0; j < kD; ++j) back.col(perm[static_cast<std::size_t>(j)]) = b.components.col(j);
    CHECK(max_abs(back - a.components) < 1e-9);
  }
  SECTION("negated data (same covariance) gives the same components") {
    const Pca b = fit_pca(RowMatrix(-X));
    CHECK(max_abs(b.components - a.components) < 1e-9);
    CHECK(max_abs(b.mean + a.mean) < 1e-12);
  }
}

TEST_CASE("PCA fitted from blocks equals the fit of the stacked blocks", "[pca][blocks]") {
  const RowMatrix X = full_rank(300, 4);
  // Uneven blocks, one of them empty (a default 0x0 matrix is fine too).
  const std::vector<Eigen::Index> sizes{1, 120, 0, 57, 122};
  std::vector<RowMatrix> blocks;
  Eigen::Index r0 = 0;
  for (Eigen::Index n : sizes) {
    blocks.emplace_back(X.middleRows(r0, n));
    r0 += n;
  }
  REQUIRE(r0 == X.rows());
  blocks.emplace_back();  // 0 x 0
  std::vector<const RowMatrix*> ptrs;
  for (const RowMatrix& B : blocks) ptrs.push_back(&B);

  const Pca whole = fit_pca(X);
  const Pca parts = fit_pca(ptrs);
  CHECK(parts.samples == 300);
  CHECK(max_abs(parts.mean - whole.mean) < 1e-12);
  CHECK(max_abs(parts.eigenvalues - whole.eigenvalues) < 1e-12 * whole.eigenvalues(0));
  CHECK(max_abs(parts.components - whole.components) < 1e-9);
  CHECK(max_abs(parts.explained_variance_ratio - whole.explained_variance_ratio) < 1e-12);

  // One block through the vector overload is the single-matrix fit.
  const Pca one = fit_pca(std::vector<const RowMatrix*>{&X});
  CHECK(one.components == whole.components);
  CHECK(one.eigenvalues == whole.eigenvalues);
}

TEST_CASE("PCA of blocks without their last rows is bitwise the fit of their copies", "[pca][blocks]") {
  // fit_training_pca drops each cycle's closing row in place (no copy of the postures).
  const RowMatrix X = full_rank(400, 6);
  const std::vector<Eigen::Index> sizes{2, 120, 1, 57, 0, 220};
  std::vector<RowMatrix> blocks, copies;
  Eigen::Index r0 = 0;
  for (Eigen::Index n : sizes) {
    blocks.emplace_back(X.middleRows(r0, n));
    copies.emplace_back(X.middleRows(r0, std::max<Eigen::Index>(0, n - 1)));
    r0 += n;
  }
  std::vector<const RowMatrix*> pb, pc;
  for (std::size_t k = 0; k < blocks.size(); ++k) {
    pb.push_back(&blocks[k]);
    pc.push_back(&copies[k]);
  }
  const Pca a = gaitflow::fit_pca(pb, 1), b = fit_pca(pc);
  CHECK(a.samples == 400 - 5);
  CHECK(a.mean == b.mean);
  CHECK(a.eigenvalues == b.eigenvalues);
  CHECK(a.components == b.components);
  CHECK(a.explained_variance_ratio == b.explained_variance_ratio);
  const Pca z = gaitflow::fit_pca(pb, 0), w = fit_pca(pb);
  CHECK(z.components == w.components);
  // A non-finite value in a dropped row is not looked at; one in a kept row is named.
  blocks[1](119, 2) = std::numeric_limits<double>::quiet_NaN();
  CHECK_NOTHROW(gaitflow::fit_pca(pb, 1));
  blocks[1](118, 2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(gaitflow::fit_pca(pb, 1), DataError);
}

TEST_CASE("PCA is accurate far from the origin (two-pass covariance)", "[pca][numerics]") {
  // Unit-scale spread around a mean of 1e6: the one-pass formula E[xx^T] - E[x]E[x]^T would lose
  // about 12 of 16 digits here (relative error ~1e-4); the two-pass fit keeps ~1e-10.
  const RowMatrix X = full_rank(300, 5);
  RowMatrix Xf = X;
  Xf.array() += 1e6;
  const Pca a = fit_pca(X);
  const Pca b = fit_pca(Xf);
  CHECK(max_abs(b.eigenvalues - a.eigenvalues) < 1e-8 * a.eigenvalues(0));
  CHECK(max_abs(b.components.topRows(10) - a.components.topRows(10)) < 1e-6);
  CHECK(max_abs(b.mean - (a.mean.array() + 1e6).matrix()) < 1e-6);
}

TEST_CASE("PCA edge cases: one dimension, constant data", "[pca]") {
  SECTION("D = 1") {
    RowMatrix X(4, 1);
    X << 1.0, 2.0, 3.0, 6.0;  // mean 3, 1/P variance (4 + 1 + 0 + 9) / 4 = 3.5
    const Pca pca = fit_pca(X);
    CHECK(pca.dim() == 1);
    CHECK(pca.mean(0) == Approx(3.0).epsilon(1e-15));
    CHECK(pca.eigenvalues(0) == Approx(3.5).epsilon(1e-14));  // 1/P, not 1/(P-1) = 14/3
    CHECK(pca.components(0, 0) == 1.0);
    CHECK(pca.explained_variance_ratio(0) == 1.0);
    CHECK(pca.project(X, 1)(3, 0) == Approx(3.0).epsilon(1e-14));
  }
  SECTION("identical postures: zero variance, ratios 0, still an orthonormal basis") {
    RowMatrix X = RowMatrix::Constant(4, kD, 0.25);  // 1/P = 0.25 is exact: mean is exact
    const Pca pca = fit_pca(X);
    CHECK(pca.eigenvalues.maxCoeff() == 0.0);
    CHECK(pca.explained_variance_ratio.maxCoeff() == 0.0);
    CHECK(pca.explained_variance_ratio.minCoeff() == 0.0);
    CHECK(max_abs(pca.components * pca.components.transpose() - Eigen::MatrixXd::Identity(kD, kD)) < 1e-12);
    CHECK(max_abs(pca.reconstruct(pca.project(X, 0)) - X) == 0.0);
  }
  SECTION("a single posture") {
    RowMatrix X = RowMatrix::Constant(1, kD, -1.0);
    const Pca pca = fit_pca(X);
    CHECK(pca.samples == 1);
    CHECK(pca.mean.isApprox(Eigen::VectorXd::Constant(kD, -1.0)));
  }
}

TEST_CASE("PCA rejects bad input", "[pca][errors]") {
  SECTION("no postures") {
    CHECK_THROWS_AS(fit_pca(RowMatrix(0, kD)), DataError);
    CHECK_THROWS_AS(fit_pca(std::vector<const RowMatrix*>{}), DataError);
    RowMatrix e1(0, kD), e2;
    CHECK_THROWS_AS(fit_pca(std::vector<const RowMatrix*>{&e1, &e2}), DataError);
  }
  SECTION("no columns") { CHECK_THROWS_AS(fit_pca(RowMatrix(3, 0)), DataError); }
  SECTION("non-finite values name the row") {
    RowMatrix X = low_rank(20, 0.0, 6);
    X(7, 4) = std::nan("");
    CHECK_THROWS_AS(fit_pca(X), DataError);
    const std::string msg = message_of([&] { fit_pca(X); });
    CHECK(msg.find("row 7") != std::string::npos);
    CHECK(msg.find("column 4") != std::string::npos);
    X(7, 4) = 0.0;
    X(12, 0) = -std::numeric_limits<double>::infinity();
    CHECK(message_of([&] { fit_pca(X); }).find("row 12") != std::string::npos);
  }
  SECTION("non-finite values in a block name the block and the row") {
    RowMatrix A = low_rank(10, 0.0, 7), B = low_rank(5, 0.0, 8);
    B(2, 30) = std::numeric_limits<double>::infinity();
    const std::vector<const RowMatrix*> blocks{&A, &B};
    CHECK_THROWS_AS(fit_pca(blocks), DataError);
    const std::string msg = message_of([&] { fit_pca(blocks); });
    CHECK(msg.find("block 1 row 2") != std::string::npos);
    CHECK(msg.find("posture row 12") != std::string::npos);
  }
  SECTION("blocks of different widths, null blocks") {
    RowMatrix A(3, kD), B(3, kD - 1);
    A.setRandom();
    B.setRandom();
    CHECK_THROWS_AS(fit_pca(std::vector<const RowMatrix*>{&A, &B}), DataError);
    CHECK_THROWS_AS(fit_pca(std::vector<const RowMatrix*>{&A, nullptr}), std::invalid_argument);
  }
  SECTION("project / reconstruct with bad sizes") {
    const RowMatrix X = low_rank(50, 0.0, 9);
    const Pca pca = fit_pca(X);
    CHECK_THROWS_AS(pca.project(X, kD + 1), UsageError);
    CHECK_THROWS_AS(pca.project(X, -1), UsageError);
    CHECK_THROWS_AS(pca.explained_variance(kD + 1), UsageError);
    CHECK_THROWS_AS(pca.project(RowMatrix(X.leftCols(kD - 1)), 3), DataError);
    CHECK_THROWS_AS(pca.reconstruct(RowMatrix::Zero(2, kD + 1)), DataError);
    CHECK_NOTHROW(pca.project(X, 0));
    CHECK_NOTHROW(pca.project(X, kD));
  }
}

// ---- nodes/discriminant.hpp: MMC (Balazia & Sojka) and the nearest-class rules, worked by hand.
#include "nodes/discriminant.hpp"

TEST_CASE("MMC: the leading eigenvector of S_b - S_w, in the span of the samples, worked by hand",
          "[pca][discriminant]") {
  using gaitflow::fit_mmc;
  SECTION("classes apart along y, spread along x: W = e_y, eigenvalue 1 (S_b = diag(0,1), S_w = diag(9,0))") {
    // Embedded in 6 dimensions (columns 2..5 zero): more dimensions than samples, as for cycles.
    RowMatrix X = RowMatrix::Zero(4, 6);
    X.row(0).head(2) << -3, -1;
    X.row(1).head(2) << 3, -1;
    X.row(2).head(2) << -3, 1;
    X.row(3).head(2) << 3, 1;
    const auto d = fit_mmc(X, {7, 7, 9, 9});
    REQUIRE(d.W.rows() == 6);
    REQUIRE(d.W.cols() == 1);  // C - 1 = 1
    CHECK(d.eigenvalues[0] == Approx(1.0));
    Eigen::VectorXd ey = Eigen::VectorXd::Zero(6);
    ey[1] = 1;
    CHECK((d.W.col(0) - ey).norm() < 1e-12);  // sign: the largest component positive
    RowMatrix t = RowMatrix::Zero(1, 6);
    t.row(0).head(2) << 2.5, -0.5;
    CHECK(d.project(t)(0, 0) == Approx(-0.5));
    CHECK_THROWS_AS(d.project(RowMatrix::Zero(1, 5)), DataError);
  }
  SECTION("class means apart along both axes: S_b - S_w = [[-5,2],[2,1]], lambda = (-4 + sqrt 52)/2") {
    // A = {(-3,-1), (3,-1)}, mean (0,-1); B = {(1,1), (7,1)}, mean (4,1); mu = (2,0).
    // S_b = 1/2 [(-2,-1)(-2,-1)^T + (2,1)(2,1)^T] = [[4,2],[2,1]]; S_w = diag(9, 0).
    RowMatrix X(4, 2);
    X << -3, -1, 3, -1, 1, 1, 7, 1;
    const auto d = fit_mmc(X, {1, 1, 2, 2});
    REQUIRE(d.W.cols() == 1);
    const double lambda = (-4 + std::sqrt(52.0)) / 2;
    CHECK(d.eigenvalues[0] == Approx(lambda));
    // (-5 - lambda) x + 2 y = 0: y / x = (5 + lambda) / 2.
    CHECK(d.W(1, 0) / d.W(0, 0) == Approx((5 + lambda) / 2));
    CHECK(d.W.col(0).norm() == Approx(1.0));
    // (6, -1.5) sits at A's height: named A by the projection although nearer B's mean in the plane.
    RowMatrix t(1, 2);
    t << 6, -1.5;
    const RowMatrix Y = d.project(X);
    const auto s = gaitflow::nearest_scores(Y, {1, 1, 2, 2}, {1, 2}, d.project(t).row(0), true);
    CHECK(s[0] > s[1]);
    const auto raw = gaitflow::nearest_scores(X, {1, 1, 2, 2}, {1, 2}, t.row(0), true);
    CHECK(raw[1] > raw[0]);
  }
  SECTION("bad input") {
    CHECK_THROWS_AS(fit_mmc(RowMatrix::Zero(3, 2), {1, 1, 1}), DataError);  // one class
    CHECK_THROWS_AS(fit_mmc(RowMatrix::Zero(3, 2), {1, 2}), DataError);     // label count
    RowMatrix X = RowMatrix::Zero(2, 2);
    X(1, 1) = std::numeric_limits<double>::quiet_NaN();
    CHECK_THROWS_WITH(fit_mmc(X, {1, 2}), Catch::Contains("row 1"));
  }
}

TEST_CASE("Nearest class mean and nearest sample scores", "[pca][discriminant]") {
  RowMatrix Y(3, 1);
  Y << 0, 1, 5;
  const Eigen::RowVectorXd y = Eigen::RowVectorXd::Constant(1, 2.0);
  const auto mean = gaitflow::nearest_scores(Y, {1, 1, 2}, {1, 2, 3}, y, true);
  CHECK(mean[0] == Approx(-1.5));  // mean 0.5
  CHECK(mean[1] == Approx(-3.0));
  CHECK(std::isinf(mean[2]));  // no rows of class 3
  CHECK(mean[2] < 0);
  const auto nn = gaitflow::nearest_scores(Y, {1, 1, 2}, {1, 2, 3}, y, false);
  CHECK(nn[0] == Approx(-1.0));  // the row 1
  CHECK(nn[1] == Approx(-3.0));
}
