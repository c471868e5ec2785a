#pragma once
// C3D motion files of the CMU database (Vicon, 41-marker set, labels "subject:MARKER").
//
// What load_c3d() reads (C3D file format, c3d.org):
//  - the 512-byte header: byte 0 = first parameter block (1-based, 512-byte blocks), byte 1 =
//    0x50; 16-bit words: number of points, analog samples per 3D frame, first and last frame,
//    scale factor (float; negative = float point data, positive = scaled int16), data start
//    block, frame rate (float);
//  - the parameter section: its 4-byte preamble (block count, processor type: 84 Intel,
//    85 DEC, 86 MIPS — all three are supported: little-endian IEEE, little-endian integers with
//    VAX F floats, big-endian IEEE), then group and parameter records. Used: POINT:USED,
//    POINT:SCALE, POINT:DATA_START (all must agree with the header), POINT:RATE, POINT:UNITS
//    (mm, cm or m; mm when absent), POINT:LABELS (+ LABELS2), POINT:Y_SCREEN (up axis),
//    ANALOG:USED / ANALOG:RATE (only to skip analog samples if the header gives none);
//  - the point data: per frame, per point x, y, z, residual word (float or int16 * scale),
//    then the frame's analog samples (skipped). A point whose residual is negative (or whose
//    coordinates are not finite) is invalid: NaN in that frame. The frame count is the
//    header's last - first + 1.
//
// Joints (method.md §1) from markers, the label prefix "xxx:" stripped: head = mean(LFHD, RFHD);
// shoulders LSHO/RSHO; elbows LELB/RELB; wrists mean(LWRA, LWRB)/mean(RWRA, RWRB);
// hips mean(LFWT, LBWT)/mean(RFWT, RBWT); knees LKNE/RKNE; ankles LANK/RANK; pelvis and neck via
// complete_derived_joints(). A joint is NaN in a frame where one of its markers is invalid.
//
// Units and axes: coordinates are scaled to metres by POINT:UNITS. The CMU lab frame is Z-up
// (POINT:Y_SCREEN = "+Z", and the data agree: the head markers are ~1.6 m up Z, the ankles
// ~0.1 m), so it is rotated into the Y-up convention of Joints by (x, y, z) -> (x, z, -y), a
// proper rotation (-90 degrees about X). A file whose Y_SCREEN is "+Y" is kept as it is.
//
// Every malformed input throws InputError(file, "byte N", what), N a 0-based file offset (or
// "POINT:LABELS" for a missing marker); every read is bounds-checked and every count is checked
// against the file size before anything is allocated for it.
#include <string>
#include <string_view>

#include "engine/messages.hpp"

namespace gaitflow {

/// Loads a C3D file as method.md §1 joints (metres, Y up). Throws InputError for any malformed or
/// unsupported file.
Joints load_c3d(const std::string& path);
/// The same for a C3D file already in memory; `name_for_errors` is the file named in errors.
Joints load_c3d_bytes(std::string_view bytes, const std::string& name_for_errors);

}  // namespace gaitflow
