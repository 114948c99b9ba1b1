#pragma once
// The projection method (Section 4.2.2, Fig. 5, Eqs. 4-5): a flaw seen at x_2d across a face by
// the 2D camera is placed on the plane y_3d = 0 of the 3D camera between the face's edges.

#include <Eigen/Core>
#include <string>

#include "pipeline/face_extraction.hpp"
#include "pipeline/geometry.hpp"

namespace billetmark::pipeline {

/// The face edge from which a 2D camera counts x_2d, expressed in the 3D camera frame. The
/// paper's Eq. 5 counts from x_max on both faces (reference/NOTES.md: on face A that is the
/// ridge, on face B the outer lower edge).
enum class ReferenceEdge { kXMax, kXMin };
const char* toString(ReferenceEdge e);

/// How x_2d becomes a distance across the face in the 3D frame.
///  - kMeasured: the paper's Eq. 4, x_2d / L = x'_3d / L', with L' between the ridge and the
///    outer edge the 3D camera found. That edge is where the face's last pixel ends: it moves
///    with the pixel grid's phase on the corner, by up to a pixel (0.6 mm along the face at the
///    default camera), and the error grows with the distance from the ridge.
///  - kNominal: x_2d counted along the fitted face from the ridge, the two planes' intersection
///    (fitted on thousands of points: sub-pixel), at the face width L. The outer edge is still
///    measured, to check the face. A billet off its nominal width by dL puts flaws off by at
///    most dL / 2 when x_2d comes from the face's centre (detection.track_face_edges).
enum class ProjectionScale { kMeasured, kNominal };
const char* toString(ProjectionScale s);
bool parseProjectionScale(const std::string& s, ProjectionScale& out);

struct ProjectionConfig {
  double face_width_m = 0.140;                ///< L of Eq. 4: the width the 2D camera measures
  ProjectionScale scale = ProjectionScale::kNominal;
  /// Rounded corners: the outer edge the 3D camera finds lies this far (along the face) inside
  /// the sharp corner x_2d counts from. For a corner of radius r seen from above, where the arc
  /// turns away from the camera: (2 - sqrt 2) r. 0 for sharp corners. Used by kMeasured only.
  double outer_edge_inset_m = 0.0;
  ReferenceEdge edge_a = ReferenceEdge::kXMax;///< where x_2d = 0 lies on face A
  ReferenceEdge edge_b = ReferenceEdge::kXMax;///< where x_2d = 0 lies on face B
  double x2d_tolerance_m = 0.002;             ///< x_2d may exceed [0, L] by this before refusal
  std::string validate() const;
  ReferenceEdge edge(Face f) const { return f == Face::kA ? edge_a : edge_b; }
};

struct ProjectionResult {
  bool ok = false;
  std::string message;                        ///< why not, when !ok
  Eigen::Vector3d point_cam_m = Eigen::Vector3d::Zero();  ///< P_proj, camera frame, y = 0
  double width_x_m = 0.0;                     ///< L' used
};

/// P_proj of a flaw start seen at x2d_m on `face`, from that face's fit (Eq. 5, z from its plane).
ProjectionResult projectFlawStart(const FaceFit& face, Face which, double x2d_m,
                                  const ProjectionConfig& config = {});

/// Inverse of Eq. 5: the x_2d that projects to x'_3d on this face (for round trips and checks).
double x2dFromProjected(const FaceFit& face, Face which, double x_cam_m,
                        const ProjectionConfig& config = {});

}  // namespace billetmark::pipeline
