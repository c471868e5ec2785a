#pragma once
// method.md §8: the action model Γ = {Ω, Ψ̄, σ_t, v̄_t} learnt from a synchronised set of cycles, and
// scoring of postures and cycles against it.
#include <cstdint>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// How the ends of the cycle are joined (method.md §8).
enum class ModelEnds {
  Periodic,  ///< default: Ψ̄, σ and v̄ wrap modulo F, every t has σ_t and v̄_t
  Splice,    ///< the paper's variant: Ψ̄ is re-splined across the junction of the cycle's end and
             ///< start (window of `splice_window` frames each side), then treated as periodic
};
inline constexpr EnumTable<ModelEnds, 2> kEndsNames{{{ModelEnds::Periodic, "periodic"}, {ModelEnds::Splice, "splice"}}};
const char* ends_name(ModelEnds e);
ModelEnds parse_ends(const std::string& s);  // throws UsageError

struct ModelOptions {
  int d = 10;  ///< direction window (postures); 1 <= d < F
  ModelEnds ends = ModelEnds::Periodic;
  int splice_window = 5;       ///< frames each side of the junction re-interpolated (Splice)
  void validate(int F) const;  ///< throws UsageError
};

struct ActionModel {
  int F = 0, b = 0, d = 10;
  std::int64_t n_cycles = 0;
  RowMatrix mean;       ///< Ψ̄ [F, b]
  RowMatrix sigma;      ///< σ_t [F, b], 1/I normalisation
  RowMatrix direction;  ///< v̄_t [F, b], unit norm (zero rows where v_t = 0)
};

/// Direction vectors of a sequence X [F, b] with window d, periodic in t:
/// v_t = (1/d) Σ_{j=t-d}^{t-1} (X^j − X^{j−1}) = (X^{t−1} − X^{t−d−1}) / d, v̄_t = v_t / ‖v_t‖
/// (indices modulo F; a zero v_t gives a zero row).
RowMatrix direction_vectors(const RowMatrix& X, int d);

/// Learns a model from I synchronised cycles given as rows of `synchronized` [I, F*b].
ActionModel learn_model(const Eigen::Ref<const RowMatrix>& synchronized, int F, int b, const ModelOptions& opt);

/// The smallest σ used as a divisor: σ_t is floored at `kSigmaFloorRel` × the model's mean σ
/// (σ = 0 where cycles coincide exactly would otherwise divide by zero).
inline constexpr double kSigmaFloorRel = 1e-3;
double sigma_floor(const ActionModel& m);

/// Deviation of a time-aligned cycle X [F, b] from the model: z(t, k) = (X(t,k) − Ψ̄(t,k)) / σ_t,k.
RowMatrix deviation_sigma(const ActionModel& m, const RowMatrix& X);

/// Per-time-step Mahalanobis distance sqrt(Σ_k z(t,k)²) of a time-aligned cycle [F].
Eigen::VectorXd mahalanobis_per_step(const ActionModel& m, const RowMatrix& X);

/// A single posture y [b]: its Mahalanobis distance to the model at the closest phase t
/// ("does this posture belong to the action"), and that phase.
double posture_distance(const ActionModel& m, const Eigen::Ref<const Eigen::RowVectorXd>& y, int* phase = nullptr);

}  // namespace gaitflow
