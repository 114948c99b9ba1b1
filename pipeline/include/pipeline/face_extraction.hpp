#pragma once
// Extraction of the billet's faces A and B from one 3D camera frame (Fig. 6 of the paper):
// crop box, normals and curvature, region growing, a RANSAC plane per face; then the faces'
// extent on the plane y_3d = 0 (x_min, x_max, L') that the projection method (Eqs. 4-5) needs,
// the ridge line and the billet's pose relative to nominal.

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "pipeline/geometry.hpp"
#include "pipeline/point_cloud.hpp"

namespace billetmark::pipeline {

enum class FaceExtractionMethod {
  kFast,   ///< organized-grid path: image-space crop, depth-image normals, grid region growing
  kPaper,  ///< Fig. 6 with PCL: CropBox, NormalEstimation, RegionGrowing, SACSegmentation
};
const char* toString(FaceExtractionMethod m);

struct FaceExtractionConfig {
  // Crop box, 3D camera frame. Only a band around y_3d = 0 is needed for Eqs. 4-5.
  double crop_x_min_m = -0.30;      ///< crop box, x_3d lower bound (m)
  double crop_x_max_m = 0.30;       ///< crop box, x_3d upper bound (m)
  double crop_y_half_m = 0.025;     ///< crop box half-length along y_3d (travel), around 0 (m)
  double crop_z_min_m = 0.35;       ///< crop box, nearest depth (m)
  double crop_z_max_m = 0.85;       ///< crop box, farthest depth (m)

  // The billet and where the camera expects it.
  double billet_width_m = 0.140;    ///< face width L of the square billet (m)
  double corner_radius_m = 0.0;     ///< the billet's corner radius r: a face's plane ends short of
                                    ///< the sharp corner, which the width check expects (m)
  double nominal_ridge_x_m = 0.0;   ///< ridge x_3d at y_3d = 0 with the billet at nominal (m)
  double nominal_ridge_z_m = 0.55;  ///< ridge depth at y_3d = 0 with the billet at nominal (m)
  double nominal_roll_rad = 0.0;    ///< billet roll seen by the camera at nominal (mounting) (rad)

  // Normals.
  int normal_step_px = 3;           ///< fast: half-width of the depth-image difference (px)
  double max_depth_jump_m = 0.010;  ///< fast: depth step across a normal's support that breaks it
  int normal_neighbours = 24;       ///< paper: k nearest neighbours for normals and curvature

  // Region growing.
  double region_angle_deg = 15.0;   ///< a point joins a region when its normal is within this of
                                    ///< the region's mean normal (fast) / its neighbour's (paper)
  double paper_smoothness_deg = 6.0;///< paper: RegionGrowing smoothness threshold (deg)
  double curvature_threshold = 0.05;///< paper: points above this curvature do not seed growth
  int region_neighbours = 30;       ///< paper: neighbours examined per point while growing
  int min_region_points = 400;      ///< regions smaller than this are ignored

  // RANSAC plane per face, then a least-squares refit on the inliers.
  double ransac_distance_m = 0.0006;///< inlier distance to the plane (m)
  int ransac_iterations = 150;      ///< hypotheses per face
  int ransac_sample_points = 4000;  ///< fast: hypotheses are scored on a sample of this size
  unsigned ransac_seed = 1;         ///< fixed seed: the same frame gives the same planes

  // Acceptance: why a frame is refused.
  double max_face_tilt_deg = 25.0;  ///< face normal vs its nominal direction
  double max_face_angle_error_deg = 4.0;  ///< angle between faces A and B vs 90 degrees
  int min_face_inliers = 1500;      ///< fewer plane inliers: too few to trust
  double face_width_tolerance = 0.06;     ///< measured face width vs billet_width_m (fraction)

  // Edges at y_3d = 0.
  double edge_band_m = 0.020;       ///< rows within this of y_3d = 0 measure the outer edges (m)
  int edge_max_gap_px = 2;          ///< dropouts bridged when walking to a face's outer edge (px)
  int min_edge_rows = 10;           ///< rows that must reach the outer edge
  double edge_quantile = 0.75;      ///< quantile of the per-row edges taken as the edge; above
                                    ///< the median because mixed pixels only shorten a row

  std::string validate() const;     ///< empty when valid, else the first field that is wrong

  /// The face width the outer-edge walk should measure, from the planes' sharp ridge to the last
  /// point within ransac_distance_m of the plane: L - r + sqrt(2 r d - d^2) on corners of radius
  /// r (the rounding leaves the plane by d there), L on sharp ones.
  double expectedFaceWidth() const;

  /// The same settings for a cloud decimated by `step` (pipeline::decimated): pixel spans
  /// divided by it and point counts by its square, none below what the steps need.
  FaceExtractionConfig decimatedBy(int step) const;
};

enum class FaceExtractionStatus {
  kOk,
  kInvalidConfig,
  kNoCloud,        ///< empty, or no valid point
  kEmptyCrop,      ///< no valid point inside the crop box
  kFaceMissing,    ///< no region with the expected orientation
  kTooFewInliers,  ///< a face's plane rests on too few points
  kBadAngle,       ///< faces not at 90 degrees, or too far from their nominal orientation
  kFaceOccluded,   ///< a face's outer edge not seen, or the face narrower/wider than the billet
};
const char* toString(FaceExtractionStatus s);

/// One face as measured.
struct FaceFit {
  bool found = false;
  Plane plane;                      ///< fitted plane (least squares on the RANSAC inliers)
  int region_points = 0;            ///< points of the grown region
  int inliers = 0;                  ///< plane inliers
  double rms_m = 0.0;               ///< RMS distance of the inliers to the plane
  double x_min_m = 0.0;             ///< lowest x_3d of the face on y_3d = 0
  double x_max_m = 0.0;             ///< highest x_3d of the face on y_3d = 0
  double width_x_m = 0.0;           ///< L' = x_max - x_min (Eq. 4)
  double width_m = 0.0;             ///< measured face width along the plane (should be ~L)
  Eigen::Vector3d edge_min_at_y0 = Eigen::Vector3d::Zero();  ///< P'_xmin
  Eigen::Vector3d edge_max_at_y0 = Eigen::Vector3d::Zero();  ///< P'_xmax
  int edge_rows = 0;                ///< rows whose outer edge was measured
};

/// The billet's pose relative to nominal, from the two planes and the ridge. Angles follow the
/// world frame W (+Y travel, +Z up): roll about +Y, yaw about +Z; offsets of the billet's centre
/// axis at y_3d = 0 along world +X (lateral) and +Z (height).
struct BilletPoseEstimate {
  double roll_rad = 0.0;
  double yaw_rad = 0.0;
  double lateral_m = 0.0;
  double height_m = 0.0;
  Eigen::Vector3d ridge_at_y0 = Eigen::Vector3d::Zero();       ///< camera frame
  Eigen::Vector3d ridge_direction = Eigen::Vector3d::UnitY();  ///< unit, y > 0
  Eigen::Vector3d centre_at_y0 = Eigen::Vector3d::Zero();      ///< billet axis, camera frame
};

struct StepTiming {
  std::string step;
  double ms = 0.0;
};

struct FaceExtractionResult {
  FaceExtractionStatus status = FaceExtractionStatus::kNoCloud;
  std::string message;              ///< why, when status != kOk
  FaceExtractionMethod method = FaceExtractionMethod::kFast;
  FaceFit a, b;
  BilletPoseEstimate pose;
  int input_points = 0;             ///< valid points in the frame
  int cropped_points = 0;           ///< valid points inside the crop box
  std::vector<StepTiming> timings;  ///< per step, in order

  bool ok() const { return status == FaceExtractionStatus::kOk; }
  const FaceFit& face(Face f) const { return f == Face::kA ? a : b; }
  double totalMs() const;
};

/// How fast the billet's cross-sections turn along it (a twisted billet), from one frame whose
/// faces were found: each face's points within inlier_m of its fitted plane and within half_m of
/// y_3d = 0 are refitted apart on either side of y_3d = 0, and the two faces' mean normal turns
/// about the ridge from the near half to the far half by the rate times the distance between the
/// halves' centroids along the ridge.
struct SectionTurnRate {
  bool ok = false;
  double rad_per_m = 0.0;  ///< turn about +pose.ridge_direction per metre along it (right hand)
  int points = 0;          ///< points used, over the four half-faces
  std::string message;     ///< why not, when !ok
};
SectionTurnRate measureSectionTurnRate(const PointCloud& cloud, const FaceExtractionResult& faces, double half_m,
                                       double inlier_m, int min_points_per_half);

/// One interface, two implementations (chosen by configuration).
class FaceExtractor {
 public:
  virtual ~FaceExtractor() = default;
  virtual FaceExtractionResult extract(const PointCloud& cloud) const = 0;
  virtual FaceExtractionMethod method() const = 0;
};

/// The extractor for a method; an invalid config makes every extract() return kInvalidConfig.
std::unique_ptr<FaceExtractor> makeFaceExtractor(FaceExtractionMethod method,
                                                 const FaceExtractionConfig& config = {});

}  // namespace billetmark::pipeline
