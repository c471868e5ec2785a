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

/// fit_pca over view(*block) of every block (the block itself, or its top rows).
template <class View>
Pca fit_pca_of(const std::vector<const RowMatrix*>& blocks, const View& view) {
  const bool several = blocks.size() > 1;
  const auto rows_of = [&view](const RowMatrix& B) { return view(B).rows(); };

  // Validate: shapes, finiteness, total row count.
  Eigen::Index P = 0, D = -1;
  for (std::size_t k = 0; k < blocks.size(); ++k) {
    if (blocks[k] == nullptr) throw std::invalid_argument("fit_pca: block " + std::to_string(k) + " is a null pointer");
    const RowMatrix& B = *blocks[k];
    const Eigen::Index rows = rows_of(B);
    if (rows == 0) continue;  // an empty block contributes nothing, whatever its width
    if (D < 0) {
      D = B.cols();
      if (D == 0) throw DataError("PCA: postures have no columns");
    } else if (B.cols() != D) {
      throw DataError("PCA: block " + std::to_string(k) + " has " + std::to_string(B.cols()) +
                      " columns, earlier blocks have " + std::to_string(D));
    }
    check_finite(view(B), k, P, several);
    P += rows;
  }
  if (P == 0) throw DataError("PCA: no postures to fit");
  const double inv_p = 1.0 / static_cast<double>(P);

  // Pass 1: the mean.
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(D);
  for (const RowMatrix* B : blocks)
    if (rows_of(*B) > 0) mean += view(*B).colwise().sum().transpose();
  mean *= inv_p;

  // Pass 2: scatter of the centred rows, C = Σ (x−m)(x−m)^T, plus the residual sum s = Σ (x−m)
  // (zero in exact arithmetic). The corrected two-pass formula C − s s^T / P removes the error
  // left by the rounded mean (Chan, Golub & LeVeque 1983).
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(D, D);
  Eigen::VectorXd s = Eigen::VectorXd::Zero(D);
  for (const RowMatrix* B : blocks) {
    if (rows_of(*B) == 0) continue;
    RowMatrix Xc = view(*B).rowwise() - mean.transpose();
    C.selfadjointView<Eigen::Lower>().rankUpdate(Xc.transpose());  // lower triangle += Xc^T Xc
    s += Xc.colwise().sum().transpose();
  }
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

Pca fit_pca(const std::vector<const RowMatrix*>& blocks) {
  return fit_pca_of(blocks, [](const RowMatrix& B) -> const RowMatrix& { return B; });
}

Pca fit_pca(const std::vector<const RowMatrix*>& blocks, Eigen::Index skip_last) {
  if (skip_last <= 0) return fit_pca(blocks);
  return fit_pca_of(blocks, [skip_last](const RowMatrix& B) { return B.topRows(std::max<Eigen::Index>(0, B.rows() - skip_last)); });
}

}  // namespace gaitflow
