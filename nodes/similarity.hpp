#pragma once
// method.md §10: similarity of two sequences of postures in the PCA space, in log form:
//   log S(a, b) = −D_M(a, b) + α · T_dir(a, b)
// D_M = Σ_j δ_j, δ_j = sqrt(Σ_k (a_jk − b_jk)² / c_jk) (a Mahalanobis distance per posture pair,
// not squared). T_dir for a window of d postures is log((v̄_a·v̄_b + 1)/2) with v̄ = (last − first)
// normalised; for longer sequences it is the mean over t of the per-step terms of the periodic
// direction vectors with window d (method.md §8). A zero direction counts as a cosine of 0; the
// argument of the log is floored at kMinDirectionTerm so opposite directions give a large finite
// penalty instead of −inf.
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

enum class Covariance {
  Pca,     ///< c_k = λ_k, the PCA eigenvalue (the metric of the PCA space; default)
  Model,   ///< c = σ_t² of the model scored against, at b's time steps (floored)
  Action,  ///< c = σ_t² of the whole-action model
};
inline constexpr EnumTable<Covariance, 3> kCovarianceNames{
    {{Covariance::Pca, "pca"}, {Covariance::Model, "model"}, {Covariance::Action, "action"}}};
const char* covariance_name(Covariance c);
Covariance parse_covariance(const std::string& s);  // throws UsageError

inline constexpr double kMinDirectionTerm = 1e-12;

/// log((cos + 1) / 2), floored.
double direction_log_term(double cos);

/// Cosine of two direction vectors (0 when either is zero).
double direction_cosine(const double* u, const double* v, int dims);

/// D_M over `rows` posture pairs. a, b, inv_c: row-major [rows, dims] (inv_c = 1 / c). `inv_c_stride`
/// is 0 when one row of inverse variances serves every posture (c_k = λ_k), dims otherwise.
double mahalanobis_sum(const double* a, const double* b, const double* inv_c, int rows, int dims, int inv_c_stride);

/// log S of two windows of d postures (rows of a and b, row stride `dims`; b's rows taken
/// cyclically from row `b_start` of an F-row sequence). inv_c as in mahalanobis_sum, but for the
/// per-step case it is indexed like b (cyclically from b_start).
double window_log_similarity(const double* a, const double* b_seq, int F, int b_start, int d, int dims,
                             const double* inv_c, int inv_c_stride, double alpha);

/// log S of two time-aligned full sequences [F, dims] with direction vectors (unit rows) va, vb.
double sequence_log_similarity(const RowMatrix& a, const RowMatrix& b, const RowMatrix& va, const RowMatrix& vb,
                               const RowMatrix& inv_c, double alpha);

}  // namespace gaitflow
