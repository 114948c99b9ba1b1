#pragma once
// The billet's cross-section at the detection station from both MT cameras' views of its corner
// glow, and x_2d under perspective.
//
// x_2d is read from a frame as centre_mm + (column - pair centre) * mm_per_px (detection.hpp):
// exact for a face square to its camera at the calibrated standoff. A rolled section (a twisted
// billet's, say) tilts each face against its camera and moves it nearer or farther, and a
// pinhole then maps the face's width unevenly: at the default 0.40 m standoff a face tilted by
// 6 degrees reads about 1 mm off at its centre line. The two cameras see one section at once,
// and the four glow columns (two edges per face) fix its roll and its shift across and up; the
// flaw's column then maps through that pose to where it lies on the face.
//
// Section frame: X across the line (+X toward face A's side), Z up, about the nominal section's
// centre axis; roll about +Y (the travel) turns +Z toward +X. Face A's x_2d grows from the ridge
// down toward +X, face B's from its lower corner up to the ridge (scene.hpp, facePointStraight).
// Each camera looks square onto its nominal face from standoff_mm, its optical axis through the
// face's centre line, its columns growing with x_2d unless flipped.

#include <string>

#include "pipeline/detection.hpp"

namespace billetmark::pipeline {

struct MtFaceView {
  double axis_px = 968.0;     ///< column of the optical axis (the nominal face's centre line)
  double mm_per_px = 0.0938;  ///< on the nominal face, mm per pixel across
  bool flip_columns = false;  ///< x_2d grows toward lower columns
};

struct MtSectionGeometry {
  double width_mm = 140.0;       ///< face width (x_2d runs 0 .. width on each face)
  double glow_inset_mm = 0.0;    ///< the corner glow peaks this far inside each edge
  double standoff_mm = 400.0;    ///< camera centre to the nominal face's centre line
  MtFaceView a, b;
  std::string validate() const;  ///< empty when valid, else what is wrong
};

struct MtSectionPose {
  bool ok = false;
  std::string message;      ///< why not, when !ok
  double roll_rad = 0.0;    ///< the section's roll against the nominal
  double dx_mm = 0.0;       ///< the section's centre across (+X), against the nominal
  double dz_mm = 0.0;       ///< ... and up (+Z)
  double glow_inset_mm = 0.0;  ///< where the glow peaks inside the edges, as solved
  double rms_px = 0.0;      ///< how well the four glow columns fit
};

/// The section's pose from the glow columns of both faces in one trigger (low and high column of
/// each camera's pair), with the glow's inset from the edges solved alongside (g.glow_inset_mm is
/// the start). Refused (ok false) for non-finite input, a solve that does not converge, a fit
/// worse than max_rms_px or an inset beyond a quarter of the face.
MtSectionPose solveMtSection(const MtSectionGeometry& g, double a_lo_px, double a_hi_px, double b_lo_px,
                             double b_hi_px, double max_rms_px = 2.0);

/// What perspective adds to x_2d as the detector reads it: the x_2d of `column_px` on face `face`
/// of the section at `pose`, less centre + (column - pair centre) * mm_per_px with the pair the
/// pose puts on that face. 0 for the nominal pose.
double perspectiveX2dCorrection(const MtSectionGeometry& g, Face face, const MtSectionPose& pose, double column_px);

/// The columns of a face's two glow lines (at g.glow_inset_mm) for a section at `pose` (low,
/// high): the forward model.
void mtGlowColumns(const MtSectionGeometry& g, Face face, const MtSectionPose& pose, double& lo_px, double& hi_px);

}  // namespace billetmark::pipeline
