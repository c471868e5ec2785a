#pragma once
// SPEC §3: walking cycles from the angle between the legs.
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// Settings of the cycle detector (times in seconds, converted with the trial's fps).
struct CycleOptions {
  double smooth_sigma_s = 0.025;       ///< Gaussian smoothing of the leg angle (3 frames at 120 fps)
  double min_peak_separation_s = 0.25; ///< maxima closer than this are one step (keep the higher)
  double min_peak_ratio = 0.5;         ///< maxima below ratio × median maximum are spurious (standing)
  double travel_window_s = 0.1;        ///< half-window for the direction of travel at a maximum
  double min_cycle_s = 0.6;            ///< plausible cycle duration, absolute bounds
  double max_cycle_s = 2.0;
  double max_cycle_ratio = 1.4;        ///< and relative to the trial's median cycle (both ways)
  double min_displacement_m = 0.2;     ///< a cycle must travel (horizontal pelvis displacement)
};

struct CycleDetection {
  std::vector<double> angle;           ///< smoothed angle between the legs, radians, per frame
  std::vector<int> left_behind;        ///< accepted maxima with the left leg behind
  std::vector<int> right_behind;       ///< accepted maxima with the right leg behind
  std::vector<Cycle> kept;
  std::vector<DiscardedCycle> discarded;
};

/// Angle between hip→ankle vectors of the left (2→13) and right (3→15) legs, per frame;
/// NaN where a joint is missing.
std::vector<double> leg_angle(const Joints& j);

/// Splits a trial into full cycles [a, b) between consecutive left-leg-behind maxima.
CycleDetection detect_cycles(const Joints& j, const CycleOptions& opt = {});

}  // namespace gaitflow
