#pragma once
// method.md §1: the 15-joint, 12-limb body model shared by every source format.
#include <array>
#include <string_view>

#include "engine/messages.hpp"

namespace gaitflow {

/// 0-based joint indices (the numbers of docs/method.md §1 minus one).
namespace joint {
inline constexpr int Pelvis = 0, LHip = 1, RHip = 2, Neck = 3, Head = 4, LShoulder = 5, LElbow = 6, LWrist = 7,
                     RShoulder = 8, RElbow = 9, RWrist = 10, LKnee = 11, LAnkle = 12, RKnee = 13, RAnkle = 14;
}

/// Joint names for messages, by 0-based index (method.md §1 order).
inline constexpr std::array<std::string_view, kJoints> kJointNames{
    "pelvis",        "left_hip",   "right_hip",  "neck",           "head",
    "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow",
    "right_wrist",   "left_knee",  "left_ankle", "right_knee",     "right_ankle"};

struct Limb {
  std::string_view name;
  int parent, child;  // 0-based joints
};

/// method.md §1 limb order (limb l is posture columns 3l..3l+2).
inline constexpr std::array<Limb, kLimbs> kLimbTable{{
    {"hip", joint::LHip, joint::RHip},
    {"torso", joint::Pelvis, joint::Neck},  // 0, 1
    {"shoulders", joint::LShoulder, joint::RShoulder},
    {"neck", joint::Neck, joint::Head},  // 2, 3
    {"left_thigh", joint::LHip, joint::LKnee},
    {"right_thigh", joint::RHip, joint::RKnee},  // 4, 5
    {"left_leg", joint::LKnee, joint::LAnkle},
    {"right_leg", joint::RKnee, joint::RAnkle},  // 6, 7
    {"left_arm", joint::LShoulder, joint::LElbow},
    {"right_arm", joint::RShoulder, joint::RElbow},  // 8, 9
    {"left_forearm", joint::LElbow, joint::LWrist},
    {"right_forearm", joint::RElbow, joint::RWrist},  // 10, 11
}};

/// Index of a limb by name (throws UsageError for an unknown name).
int limb_index(std::string_view name);

/// Fill the derived joints of every frame: pelvis = mean(hips), neck = mean(shoulders).
/// Parsers set joints 2,3,5..15 and call this.
void complete_derived_joints(Joints& j);

}  // namespace gaitflow
