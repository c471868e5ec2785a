// method.md §4: PCA space Ω. See pca.hpp for the conventions (1/P covariance, clamping, signs).
#include "nodes/pca.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "engine/errors.hpp"

namespace gaitflow {

namespace {

void check_b(int b, int dim, const char* what) {
  if (b < 0 || b > dim)
    throw UsageError(std::string("PCA ") + what + ": b = " + std::to_string(b) +
                     " dimensions requested, the space has " + std::to_string(dim));
}

/// Throws DataError at the first non-finite value of `block` (block `k`, first stacked row
/// `row0`). `several` selects whether the message names the block.
template <class Block>
void check_finite(const Block& block, std::size_t k, Eigen::Index row0, bool several) {
  if (block.allFinite()) return;  // fast path; locate the culprit only on failure
  for (Eigen::Index r = 0; r < block.rows(); ++r)
    for (Eigen::Index c = 0; c < block.cols(); ++c)
      if (!std::isfinite(block(r, c))) {
        std::string where = several ? "block " + std::to_string(k) + " row " + std::to_string(r) + " (posture row " +
                                          std::to_string(row0 + r) + ")"
                                    : "posture row " + std::to_string(r);
        throw DataError("PCA: non-finite value (" + std::to_string(block(r, c)) + ") in " + where + ", column " +
                        std::to_string(c));
      }
}

}  // namespace

double Pca::explained_variance(int b) const {
  check_b(b, dim(), "explained variance");
  return explained_variance_ratio.head(b).sum();
}

std::vector<double> Pca::cumulative_explained() const {
  std::vector<double> out;
  double c = 0;
  for (Eigen::Index k = 0; k < explained_variance_ratio.size(); ++k) out.push_back(c += explained_variance_ratio[k]);
  return out;
}

RowMatrix Pca::project(const RowMatrix& X, int b) const {
  check_b(b, dim(), "projection");
  if (X.cols() != mean.size())
    throw DataError("PCA projection: postures have " + std::to_string(X.cols()) + " columns, the space has " +
                    std::to_string(mean.size()));
  RowMatrix Y = (X.rowwise() - mean.transpose()) * components.topRows(b).transpose();
  return Y;
}

RowMatrix Pca::reconstruct(const RowMatrix& Y) const {
  if (Y.cols() > mean.size())
    throw DataError("PCA reconstruction: " + std::to_string(Y.cols()) + " coordinates given, the space has " +
                    std::to_string(mean.size()));
  RowMatrix X = Y * components.topRows(Y.cols());
  X.rowwise() += mean.transpose();
  return X;
}

Pca fit_pca(const RowMatrix& X) { return fit_pca(std::vector<const RowMatrix*>{&X}); }

namespace {

/// The fit of the blocks for_each(f) hands to f(k, block) in order (block k: a matrix or a view
/// of one), two passes: the checks and the mean, then the scatter.
template <class ForEach>
Pca fit_pca_of(const ForEach& for_each, bool several) {
  // Pass 1: shapes, finiteness, the row count and the column sums.
  Eigen::Index P = 0, D = -1;
  Eigen::VectorXd mean;
  for_each([&](std::size_t k, const auto& B) {
    const Eigen::Index rows = B.rows();
    if (rows == 0) return;  // an empty block contributes nothing, whatever its width
    if (D < 0) {
      D = B.cols();
      if (D == 0) throw DataError("PCA: postures have no columns");
      mean = Eigen::VectorXd::Zero(D);
    } else if (B.cols() != D) {
      throw DataError("PCA: block " + std::to_string(k) + " has " + std::to_string(B.cols()) +
                      " columns, earlier blocks have " + std::to_string(D));
    }
    check_finite(B, k, P, several);
    P += rows;
    mean += B.colwise().sum().transpose();
  });
  if (P == 0) throw DataError("PCA: no postures to fit");
  const double inv_p = 1.0 / static_cast<double>(P);
  mean *= inv_p;

  // Pass 2: scatter of the centred rows, C = Σ (x−m)(x−m)^T, plus the residual sum s = Σ (x−m)
  // (zero in exact arithmetic). The corrected two-pass formula C − s s^T / P removes the error
  // left by the rounded mean (Chan, Golub & LeVeque 1983).
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(D, D);
  Eigen::VectorXd s = Eigen::VectorXd::Zero(D);
  for_each([&](std::size_t, const auto& B) {
    if (B.rows() == 0) return;
    RowMatrix Xc = B.rowwise() - mean.transpose();
    C.selfadjointView<Eigen::Lower>().rankUpdate(Xc.transpose());  // lower triangle += Xc^T Xc
    s += Xc.colwise().sum().transpose();
  });
  C.selfadjointView<Eigen::Lower>().rankUpdate(s, -inv_p);
  C *= inv_p;
  // The solver reads only the lower triangle; fill the upper one too for a clean matrix.
  C.triangularView<Eigen::StrictlyUpper>() = C.transpose();

  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(C, Eigen::ComputeEigenvectors);
  if (eig.info() != Eigen::Success)
    throw DataError("PCA: the eigen-decomposition of the posture covariance did not converge");

  // Eigen returns ascending eigenvalues with eigenvectors in columns; reverse both.
  const int d = static_cast<int>(D);
  Pca pca;
  pca.mean = std::move(mean);
  pca.samples = P;
  pca.eigenvalues.resize(D);
  pca.components.resize(D, D);
  for (int i = 0; i < d; ++i) {
    const int src = d - 1 - i;
    pca.eigenvalues(i) = std::max(0.0, eig.eigenvalues()(src));
    Eigen::VectorXd v = eig.eigenvectors().col(src);
    // Sign convention: the component of largest magnitude is positive; strict '>' keeps the
    // first one on ties.
    Eigen::Index arg = 0;
    for (Eigen::Index j = 1; j < D; ++j)
      if (std::abs(v(j)) > std::abs(v(arg))) arg = j;
    if (v(arg) < 0) v = -v;
    pca.components.row(i) = v.transpose();
  }

  const double total = pca.eigenvalues.sum();
  pca.explained_variance_ratio = total > 0 ? Eigen::VectorXd(pca.eigenvalues / total) : Eigen::VectorXd::Zero(D);
  return pca;
}

}  // namespace

Pca fit_pca(const std::vector<const RowMatrix*>& blocks) { return fit_pca(blocks, 0); }

namespace {

/// Hands block k to f(k, view): the block itself, or its top rows.
template <class F>
void visit_block(const F& f, std::size_t k, const RowMatrix& B, Eigen::Index skip_last) {
  if (skip_last <= 0) f(k, B);
  else f(k, B.topRows(std::max<Eigen::Index>(0, B.rows() - skip_last)));
}

}  // namespace

Pca fit_pca(const std::vector<const RowMatrix*>& blocks, Eigen::Index skip_last) {
  for (std::size_t k = 0; k < blocks.size(); ++k)
    if (blocks[k] == nullptr) throw std::invalid_argument("fit_pca: block " + std::to_string(k) + " is a null pointer");
  return fit_pca_of(
      [&](const auto& f) {
        for (std::size_t k = 0; k < blocks.size(); ++k) visit_block(f, k, *blocks[k], skip_last);
      },
      blocks.size() > 1);
}

Pca fit_pca(const PcaBlocks& blocks, Eigen::Index skip_last, bool several) {
  return fit_pca_of(
      [&](const auto& f) {
        std::size_t k = 0;
        blocks([&](const RowMatrix& B) { visit_block(f, k++, B, skip_last); });
      },
      several);
}

}  // namespace gaitflow
