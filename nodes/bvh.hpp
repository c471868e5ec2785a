#pragma once
// BVH motion files of the cgspeed / B. Hahne "cmuconvert" MotionBuilder-friendly release of the
// CMU database (ROOT Hips, LHipJoint, LeftUpLeg, ...; 31 joints, 96 channels, 120 fps).
//
// What load_bvh() does (method.md §1):
//  - parses HIERARCHY (ROOT / JOINT / End Site, OFFSET, CHANNELS with any order of the six
//    X/Y/Z position/rotation channels) and MOTION (Frames:, Frame Time:, one row per frame);
//  - forward kinematics per standard BVH: a joint's local transform is
//    translate(OFFSET + position channels) * R_1 * R_2 * R_3, the rotations (degrees) multiplied
//    in the order the CHANNELS line lists them (intrinsic; "Zrotation Yrotation Xrotation" gives
//    Rz * Ry * Rx); world = parent world * local;
//  - drops frame 1, the T-pose cgspeed adds, so frame t matches AMC/C3D frame t;
//  - scales lengths to metres like the CMU ASF/AMC they were converted from (`:units length
//    0.45`): metres = value / 0.45 * 0.0254; the axes are kept (Y up, as the CMU world);
//  - maps joints (a joint is the origin of the named BVH joint = the start of that bone):
//    LeftUpLeg -> left hip, RightUpLeg -> right hip, LeftLeg/RightLeg -> knees,
//    LeftFoot/RightFoot -> ankles, LeftArm/RightArm -> shoulders, LeftForeArm/RightForeArm ->
//    elbows, LeftHand/RightHand -> wrists, head = the End Site of Head; pelvis and neck via
//    complete_derived_joints();
//  - fills Joints::feet when the hierarchy has LeftFoot -> LeftToeBase (and the right side): toe
//    = the toe base's End Site, heel = the foot joint dropped by the toe base's vertical OFFSET,
//    rigidly with the foot (method.md "Gait events": the skeleton has no heel joint).
//
// Known property of the data (every cgspeed MotionBuilder file here): the skeleton has no
// thorax bone — JOINT Neck has OFFSET 0 0 0 where the ASF's thorax is ~2.2 units (07: 2.21314 =
// 0.125 m) — so shoulders, neck, head, arms sit ~0.125 m lower along the trunk than by FK of the
// AMC, while the legs, the pelvis and the limb directions agree with AMC FK (07_01: < 0.1 mm).
//
// The Daz-friendly cgspeed variant (ROOT hip, abdomen, chest, lThigh, lShin, ...) is rejected
// with an InputError that says so: it is retargeted onto a generic Daz figure (bone lengths are
// the figure's, not the subject's; e.g. subject 16's femur is 0.397 m in its ASF but lThigh is
// 36.8 cm and lShin 45.1 cm vs the ASF tibia's 0.439 m), so use the AMC of the same trial.
//
// Every malformed input throws InputError(file, "line N", what); counts are checked against the
// file size before anything is allocated for them, and rows are stored as they are read (not
// allocated from Frames:), so memory follows the rows the file really holds. Frame Time must
// give a rate of kMinFps..kMaxFps (1..10000 Hz).
#include <string>
#include <string_view>

#include "engine/messages.hpp"

namespace gaitflow {

/// Loads a cgspeed MotionBuilder-friendly BVH file as method.md §1 joints (metres, Y up), without
/// its first (T-pose) frame. Throws InputError for any malformed or unsupported file.
Joints load_bvh(const std::string& path);
/// The same for a BVH file already in memory; `name_for_errors` is the file named in errors.
Joints load_bvh_bytes(std::string_view text, const std::string& name_for_errors);

}  // namespace gaitflow
