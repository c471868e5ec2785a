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
// Joints (method.md §1) from markers, the label prefix "xxx:" stripped, by a marker set
// (nodes/c3d_markers.hpp): the CMU set (head = mean(LFHD, RFHD); shoulders LSHO/RSHO; elbows
// LELB/RELB; wrists mean(LWRA, LWRB)/mean(RWRA, RWRB); hips mean(LFWT, LBWT)/mean(RFWT, RBWT);
// knees LKNE/RKNE; ankles LANK/RANK), Plug-in Gait (the same but hips by regression from
// LASI/RASI/LPSI/RPSI), auto-detected, or a user map; pelvis and neck via
// complete_derived_joints(). A joint is NaN in a frame where one of its markers is invalid.
// Joints::feet from LHEE/LTOE/RHEE/RTOE where the file has them. Joints::file_events from the
// EVENT group (CONTEXTS Left/Right, LABELS Foot Strike/Foot Off, TIMES), in seconds from the
// file's first frame. A file without the markers of any set: DataError listing its markers.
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
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

struct MarkerSet;

/// Loads a C3D file as method.md §1 joints (metres, Y up). Throws InputError for any malformed or
/// unsupported file, DataError for one whose markers fit no set. `marker_map`: a user map file
/// (docs/data.md); empty = auto-detect the built-in sets.
Joints load_c3d(const std::string& path, const std::string& marker_map = {});
/// The same for a C3D file already in memory; `name_for_errors` is the file named in errors.
Joints load_c3d_bytes(std::string_view bytes, const std::string& name_for_errors);
/// The same with a given marker set (nullptr: auto-detect).
Joints load_c3d_bytes_as(std::string_view bytes, const std::string& name_for_errors, const MarkerSet* set);

/// What `gaitflow info FILE.c3d` prints: the file's layout, analog channels (not used), labels,
/// the marker set that fits (or why none does) and the events.
struct C3dInfo {
  std::size_t points = 0, frames = 0, first_frame = 0;
  double rate = 0;
  std::string units;
  std::size_t analog_channels = 0, analog_per_frame = 0;
  double analog_rate = 0;
  std::vector<std::string> labels;
  std::string marker_set, marker_set_error;
  std::vector<FileEvent> events;
};
C3dInfo read_c3d_info(const std::string& path, const std::string& marker_map = {});

}  // namespace gaitflow
