#pragma once
// Anatomical joint centres from surface markers (issue 17; method.md §1, "CMU anatomical").
//
// The CMU 41-marker set puts markers on bony landmarks, not on joint centres: LFWT/RFWT and
// LBWT/RBWT over the anterior and posterior superior iliac spines (the CMU marker guide's "front"
// and "back waist"), LSHO/RSHO on the acromions, LELB on the lateral humeral epicondyle, LKNE on
// the lateral femoral epicondyle, LANK on the lateral malleolus, C7, T10, CLAV (jugular notch)
// and STRN (xiphoid process) on the trunk, four head markers on a headband. The rules below move
// each to the joint centre the ASF skeleton uses:
//  - hips: Harrington et al. (2007) on the waist markers (hip_joint_centres, c3d_markers.hpp);
//  - shoulders: Rab, Petuskey & Bagley (2002), Gait Posture 15:113-119: the glenohumeral centre
//    lies 17% of the acromion-to-acromion distance below the acromion marker, along the thorax's
//    superior axis;
//  - thorax frame: ISB, Wu et al. (2005), J Biomech 38:981-992 (T10 stands in for T8): origin
//    CLAV; y from mid(STRN, T10) to mid(CLAV, C7); z normal to the plane of CLAV, C7 and
//    mid(STRN, T10), to the right; x = y × z, anterior;
//  - knees, ankles, elbows: the joint centre lies medial of the lateral marker by half the joint's
//    width plus the marker's radius (Davis et al. 1991, Hum Mov Sci 10:575-587; Vicon Plug-in
//    Gait), the medial direction being the pelvis's (knee, ankle) or thorax's (elbow) left-right
//    axis made orthogonal to the segment. CMU's C3D files carry no subject measurements, so the
//    widths are fixed adult values (MarkerSet::knee_offset etc.);
//  - wrists: Plug-in Gait's rule: the wrist-bar midpoint mid(WRA, WRB) moved towards the palm by
//    half the wrist's thickness plus the marker radius, along the normal to the bar and the
//    forearm (wrist_joint_centre);
//  - head: the mean of the four head markers (the headband's centre).
// The neck stays derived (mean of the shoulders, as for every format: the AMC's neck joint is the
// mean of its humerus starts, not the ASF's lower neck).
#include <Eigen/Core>
#include <array>

namespace gaitflow {

/// An orthonormal right-handed segment frame: x anterior, y superior, z to the right.
struct SegmentFrame {
  Eigen::Vector3d origin, x, y, z;
};

/// The ISB thorax frame (Wu et al. 2005) from C7, CLAV (IJ), STRN (PX) and T10 (for T8).
SegmentFrame thorax_frame(const Eigen::Vector3d& c7, const Eigen::Vector3d& clav, const Eigen::Vector3d& strn,
                          const Eigen::Vector3d& t10);

/// The pelvis frame of hip_joint_centres (origin mid-ASIS; z LASI to RASI; x anterior in the
/// plane of the ASISs and mid-PSIS; y = z × x).
SegmentFrame pelvis_frame(const Eigen::Vector3d& lasi, const Eigen::Vector3d& rasi, const Eigen::Vector3d& mid_psis);

/// Left and right glenohumeral centres by Rab et al. (2002): each acromion marker moved by
/// `fraction` (0.17) × |RSHO − LSHO| along −thorax.y.
std::array<Eigen::Vector3d, 2> shoulder_joint_centres(const Eigen::Vector3d& lsho, const Eigen::Vector3d& rsho,
                                                      const SegmentFrame& thorax, double fraction = 0.17);

/// A joint centre `offset` (metres) medial of the lateral marker `marker`: along `medial`, made
/// orthogonal to the segment from `proximal` to `marker`. NaN in, NaN out.
Eigen::Vector3d medial_joint_centre(const Eigen::Vector3d& marker, const Eigen::Vector3d& proximal,
                                    const Eigen::Vector3d& medial, double offset);

/// The wrist centre from the wrist-bar markers (thumb side `wra`, little-finger side `wrb`) and
/// the elbow centre: mid(wra, wrb) + offset × the palmar unit normal to the bar and the forearm,
/// (elbow − mid) × (wrb − wra) on the left, its negative on the right (palm forward, thumb out).
Eigen::Vector3d wrist_joint_centre(const Eigen::Vector3d& wra, const Eigen::Vector3d& wrb, const Eigen::Vector3d& elbow,
                                   bool left, double offset);

}  // namespace gaitflow
