#include "nodes/body_model.hpp"

#include "engine/errors.hpp"

namespace gaitflow {

int limb_index(std::string_view name) {
  for (int l = 0; l < kLimbs; ++l)
    if (kLimbTable[l].name == name) return l;
  throw UsageError("unknown limb '" + std::string(name) +
                   "' (known: hip, torso, shoulders, neck, left_thigh, right_thigh, left_leg, "
                   "right_leg, left_arm, right_arm, left_forearm, right_forearm)");
}

void complete_derived_joints(Joints& j) {
  auto& x = j.xyz;
  for (int c = 0; c < 3; ++c) {
    x.col(3 * joint::Pelvis + c) = 0.5 * (x.col(3 * joint::LHip + c) + x.col(3 * joint::RHip + c));
    x.col(3 * joint::Neck + c) = 0.5 * (x.col(3 * joint::LShoulder + c) + x.col(3 * joint::RShoulder + c));
  }
}

}  // namespace gaitflow
