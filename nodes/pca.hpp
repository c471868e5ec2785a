#pragma once
// method.md §4: the PCA space Ω shared by all subject models.
//
// Ω is fitted once over all postures of the training cycles: mean ψ̄ and the eigenvectors
// e_1..e_D of the posture covariance, sorted by descending eigenvalue. A posture ψ projects to b
// dimensions as ψ̃ = [e_1..e_b]^T (ψ − ψ̄).
//
// Conventions (fixed so that Ω is reproducible across runs, input orders and thread counts):
//  * Covariance is normalised by 1/P (P = number of postures), i.e. the maximum-likelihood
//    estimate, not the unbiased 1/(P-1). The eigenvectors and the explained-variance ratios do
//    not depend on this choice; only the absolute eigenvalues scale by (P-1)/P.
//  * Eigenvalues are clamped at >= 0 (the covariance is positive semi-definite; tiny negatives
//    are round-off).
//  * Sign: every eigenvector is flipped so that its component of largest magnitude is positive
//    (on an exact tie of magnitudes, the first such component decides).
//  * Eigenvectors of a repeated eigenvalue (e.g. the null space of rank-deficient data) span a
//    well-defined subspace, but the basis inside it is not unique and follows round-off.
#include <Eigen/Core>
#include <functional>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

struct Pca {
  Eigen::VectorXd mean;                      ///< ψ̄, [D]
  RowMatrix components;                      ///< [D, D]; row i = eigenvector e_{i+1}
  Eigen::VectorXd eigenvalues;               ///< [D], descending, >= 0 (1/P covariance)
  Eigen::VectorXd explained_variance_ratio;  ///< [D], eigenvalue / sum; all 0 if the sum is 0
  Eigen::Index samples = 0;                  ///< P, the number of postures fitted

  /// D, the posture dimension (kPostureDim for real data).
  int dim() const { return static_cast<int>(mean.size()); }

  /// Fraction of the variance explained by the first b components (sum of the first b ratios).
  /// Throws UsageError unless 0 <= b <= dim().
  double explained_variance(int b) const;
  /// explained_variance(b) for b = 1..dim(): the running sums of the ratios.
  std::vector<double> cumulative_explained() const;

  /// Projects the rows of X (P x D) onto the first b components: (X − ψ̄) · [e_1..e_b], P x b.
  /// Throws UsageError unless 0 <= b <= dim(), DataError if X does not have D columns.
  RowMatrix project(const RowMatrix& X, int b) const;

  /// Inverse of project for the first b = Y.cols() components: Y · [e_1..e_b]^T + ψ̄, P x D.
  /// Exact for postures lying in the span of those components. Throws DataError if b > dim().
  RowMatrix reconstruct(const RowMatrix& Y) const;
};

/// Fits Ω to the postures in the rows of X (P x D, any D >= 1).
/// Throws DataError if X has no rows or no columns or holds a non-finite value (the message
/// names the row and column).
Pca fit_pca(const RowMatrix& X);

/// Fits Ω to the rows of several blocks taken together, as if they were stacked in order, without
/// concatenating them (e.g. one block per training cycle). Two passes over the blocks: the mean
/// first, then the scatter of the mean-centred rows (with the corrected two-pass term that
/// removes the residual of the mean), so there is no catastrophic cancellation.
/// Empty blocks are allowed; all non-empty blocks must have the same number of columns.
/// Throws DataError for no rows in total, mismatched columns, or a non-finite value (naming the
/// block and the row, both 0-based, and the row's index in the stack); std::invalid_argument for
/// a null pointer.
Pca fit_pca(const std::vector<const RowMatrix*>& blocks);
/// The same fit of every block without its last `skip_last` rows (for training cycles, whose
/// last row closes the period and is not a posture of the cycle), without copying the blocks:
/// bitwise fit_pca() of the blocks' topRows(rows - skip_last) copies. A block with fewer rows
/// counts as empty.
Pca fit_pca(const std::vector<const RowMatrix*>& blocks, Eigen::Index skip_last);

/// A sequence of blocks handed over one at a time: blocks(f) calls f(block) for each, in order,
/// the same blocks every call (e.g. slices of cycles read from the store, issue 19).
using PcaBlock = std::function<void(const RowMatrix&)>;
using PcaBlocks = std::function<void(const PcaBlock&)>;
/// The same fit of such a sequence (it is walked twice), bitwise fit_pca(vector of the same
/// blocks, skip_last) without holding them together. `several`: error messages name the block.
Pca fit_pca(const PcaBlocks& blocks, Eigen::Index skip_last, bool several = true);

}  // namespace gaitflow
