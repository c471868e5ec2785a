#pragma once
// Spatio-temporal gait parameters per stride and per trial (method.md "Gait events and
// spatio-temporal parameters"), from one method's events (nodes/gait_events.hpp), the heel
// positions and the pelvis.
#include <array>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// A parameter: its name (store dataset, CSV column), unit, the physiological limits outside
/// which a trial's value is flagged (walking of any adult; wider than the normal ranges), and
/// the published normal range of healthy adults at their comfortable speed (NaN: none cited).
struct GaitParameter {
  const char* name;
  const char* unit;
  double limit_low, limit_high;
  double normal_low, normal_high;
  const char* source;  ///< citation of the normal range ("" when none)
};

inline constexpr double kNoRange = -1;  ///< normal_low/high of a parameter without a cited range

/// Indices into Stride::values.
namespace gp {
inline constexpr int StrideTime = 0, StrideLength = 1, Cadence = 2, Speed = 3, StepTime = 4, StepLength = 5,
                     StepWidth = 6, Stance = 7, Swing = 8, DoubleSupport = 9;
}
inline constexpr const char* kPerryBurnfield = "Perry & Burnfield 2010";
inline constexpr const char* kBohannon = "Bohannon & Andrews 2011";
inline constexpr std::array<GaitParameter, 10> kGaitParameters{{
    {"stride_time", "s", 0.6, 2.0, 0.92, 1.2, kPerryBurnfield},
    {"stride_length", "m", 0.5, 2.2, 1.25, 1.6, kPerryBurnfield},
    {"cadence", "steps/min", 60, 200, 100, 130, kPerryBurnfield},
    {"speed", "m/s", 0.3, 2.5, 1.2, 1.5, kBohannon},
    {"step_time", "s", 0.3, 1.0, 0.46, 0.6, kPerryBurnfield},
    {"step_length", "m", 0.25, 1.1, 0.62, 0.8, kPerryBurnfield},
    {"step_width", "m", 0.0, 0.4, kNoRange, kNoRange, ""},
    {"stance", "% of stride", 50, 80, 58, 62, kPerryBurnfield},
    {"swing", "% of stride", 20, 50, 38, 42, kPerryBurnfield},
    {"double_support", "% of stride", 1, 50, 16, 24, kPerryBurnfield},
}};

/// The strides of `ev` (each foot's consecutive heel strikes a, b with (b - a)/fps within the
/// cycle detector's 0.6..2.0 s and the other foot's heel strike c inside): per stride, in
/// frame order (left and right interleaved by start):
///   stride_time = (b - a)/fps; stride_length = |heel(b) - heel(a)| (horizontal);
///   cadence = 120 / stride_time (steps/min); speed = horizontal pelvis displacement a->b / stride_time;
///   step (this foot's step, ending at b): step_time = (b - c)/fps, step_length and step_width =
///   the other heel -> this heel at b along and across the stride direction (heel(b) - heel(a));
///   stance = (first own toe off in (a, b) - a), swing = 100 - stance, double support =
///   (first other toe off in (a, c) - a) + (own toe off - c), each in % of the stride.
/// A value whose events are missing or out of order is NaN. `heel_toe` is heel_and_toe(j).
std::vector<Stride> compute_strides(const Joints& j, const RowMatrix& heel_toe, const GaitEvents& ev);

/// Per parameter over a trial's strides: the mean of the left strides, of the right ones, of
/// all, the s.d. over all (1/n), and the symmetry index SI = 100 (L - R) / ((L + R) / 2)
/// (Robinson et al. 1987), NaN where undefined. Columns of GaitSummary::values.
inline constexpr std::array<const char*, 5> kGaitSummaryColumns{"left", "right", "mean", "sd", "symmetry_index"};
struct GaitSummary {
  std::vector<std::array<double, 5>> values;  ///< one row per kGaitParameters entry
  std::size_t strides = 0;
  /// Named flags of trial means outside kGaitParameters' physiological limits, e.g.
  /// "cadence_outside_limits"; also "no_strides" when the trial has none.
  std::vector<std::string> flags;
};
GaitSummary summarize_strides(const std::vector<Stride>& strides);

/// "a,b,c" of the flags ("" when none).
std::string joined_flags(const std::vector<std::string>& flags);

}  // namespace gaitflow
