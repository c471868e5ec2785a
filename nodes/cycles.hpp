#pragma once
// method.md §3: walking cycles from the angle between the legs.
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// Settings of the cycle detector (times in seconds, converted with the trial's fps).
struct CycleOptions {
  double smooth_sigma_s = 0.025;        ///< Gaussian smoothing of the leg angle (3 frames at 120 fps)
  double min_peak_separation_s = 0.25;  ///< maxima closer than this are one step (keep the higher)
  double min_peak_ratio = 0.5;          ///< maxima below ratio × median maximum are spurious (standing)
  double travel_window_s = 0.1;         ///< half-window for the direction of travel at a maximum
  double min_cycle_s = 0.6;             ///< plausible cycle duration, absolute bounds
  double max_cycle_s = 2.0;
  double max_cycle_ratio = 1.4;     ///< and relative to the trial's median cycle (both ways)
  double min_displacement_m = 0.2;  ///< a cycle must travel (horizontal pelvis displacement)
  // Implausible motion (finite values no body makes, e.g. a corrupt file): checked per cycle.
  double max_position_m = 1e4;        ///< no joint farther than this from the origin
  double max_joint_speed_mps = 20.0;  ///< no joint faster than this between two frames (real: <= 7)
  /// Limb length within this fraction of its cycle median. The AMC skeleton's neck limb (from
  /// the mean of the shoulders, which the clavicles move) varies by up to 28% in one real cycle
  /// (03_03), other cycles up to 8%; every other limb of every real cycle stays within 4%.
  double max_limb_deviation = 0.5;
};

struct CycleDetection {
  std::vector<double> angle;      ///< smoothed angle between the legs, radians, per frame
  /// Candidate maxima of `angle` (local maxima at least min_peak_separation_s apart), in frame
  /// order, and what became of each (`maxima_kind`, same length): "left behind" (a cycle
  /// boundary), "right behind", "too low" (below min_peak_ratio x the median maximum) or
  /// "neither leg behind" (not travelling, or neither ankle behind the pelvis).
  std::vector<int> maxima;
  std::vector<std::string> maxima_kind;
  std::vector<int> left_behind;   ///< accepted maxima with the left leg behind
  std::vector<int> right_behind;  ///< accepted maxima with the right leg behind
  std::vector<Cycle> kept;
  std::vector<DiscardedCycle> discarded;
  std::size_t candidates = 0;  ///< complete cycles (between two left-behind maxima) checked
  /// Indices into `discarded` of the candidates discarded for implausible motion (joint speed,
  /// position, limb length): values no body produces, i.e. a corrupt file.
  std::vector<std::size_t> implausible;
};

/// Angle between hip→ankle vectors of the left (2→13) and right (3→15) legs, per frame;
/// NaN where a joint is missing.
std::vector<double> leg_angle(const Joints& j);

/// Splits a trial into full cycles [a, b) between consecutive left-leg-behind maxima.
CycleDetection detect_cycles(const Joints& j, const CycleOptions& opt = {});

/// The discard reasons that name a rule's boundaries (method.md §3: no boundary in the trial,
/// rule 7: no opposite boundary inside a candidate).
struct CycleBoundaryNames {
  const char* none_in_trial;
  const char* none_inside;
};
inline constexpr CycleBoundaryNames kLegAngleBoundaries{"no left-leg-behind maximum in the trial",
                                                        "no right-leg-behind maximum inside"};

/// Step 4 of detect_cycles on any boundaries: candidates [L_i, L_{i+1}) (L ascending) checked by
/// method.md §3's rules 1-9, rule 7 requiring a frame of `inside` strictly inside; replaces
/// out.kept, discarded, candidates and implausible (detect_cycles calls it with the left- and
/// right-behind maxima; ingest's `--cycles heel-strike` with one foot's heel strikes and the
/// other's).
void split_cycles_at(const Joints& j, const std::vector<int>& L, const std::vector<int>& inside,
                     const CycleBoundaryNames& names, CycleDetection& out, const CycleOptions& opt = {});

/// The cycle detector's Gaussian smoothing (σ in frames), which ignores NaN samples and
/// renormalises over the finite ones; the gait-event signals use it too.
std::vector<double> smooth_signal(const std::vector<double>& x, double sigma_frames);

}  // namespace gaitflow
