#pragma once
// The SIFT-like descriptor of the flaw's start point (Section 4.2.1, Eqs. 2-3), computed on
// patches resampled into face coordinates (mm on the face plane), so that the 2D camera's square
// view under UV light and the 3D camera's oblique view under its own light describe the same
// thing. Beside it, OpenCV's SIFT descriptor at the same keypoint, searched the same way: the
// baseline a user would reach for instead.
//
// Face coordinates of a patch: `across` grows with x_2d (toward -x_3d, Eq. 5), `along` grows
// toward the billet's tail (behind the head). A FaceGrid stores samples at a fixed pitch with
// column index along `across` and row index along `along`.
//
// Eq. 2, as implemented: the patch around the keypoint is split into n = grid x grid square
// subdivisions; pixel j of subdivision i has gradient magnitude g_ij and direction theta_ij, and
//     d_i = ( sum_j g_ij cos(m theta_ij), sum_j g_ij sin(m theta_ij) ).
// With m = 2 (the default) d_i describes orientation, not direction: the UV image shows the
// flaw as a bright particle line, the cleaned surface under white light as a faint dark crack,
// and their edges then vote alike. D is L2-normalised, clipped and renormalised (as SIFT) against
// lighting; samples are normalised by their median and MAD and clipped, magnitudes compressed,
// and the flaw's own band (bright particles under UV, a faint crack after cleaning) is left out,
// so that D describes the texture around the start, which both cameras see alike.
// Eq. 3: dist = ||D_3d - D_2d||; a match needs dist <= h1.

#include <opencv2/core.hpp>

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/point_cloud.hpp"

namespace billetmark::pipeline {

struct DescriptorConfig {
  int grid = 4;                      ///< subdivisions per side: n = grid * grid (Eq. 2)
  int harmonic_m = 2;                ///< m of Eq. 2 (1 = gradient direction, 2 = orientation)
  double cell_mm = 3.0;              ///< side of one subdivision on the face, mm
  double sample_mm = 0.4;            ///< pitch of the face-coordinate resampling, mm
  double smooth_mm = 0.5;            ///< Gaussian sigma applied before gradients, mm (0 = off)
  double clip_sigma = 2.0;           ///< samples normalised by median and MAD, clipped here (0 = off)
  /// The flaw's band left out of D, half-width, mm (0 = off). Wider than the patch's half (6.4 mm)
  /// by default, so that D describes the texture ahead of the start and none of the flaw: under
  /// UV the particle line's halo reaches 6 mm either side of a 2 mm wide flaw.
  double flaw_mask_half_width_mm = 7.0;
  double flaw_mask_before_mm = 1.0;  ///< the band starts this far ahead of the start point, mm
  double clip = 0.2;                 ///< cap on each normalised component before renormalising
  bool compress_magnitude = true;    ///< g -> g / (g + median g) before summing
  double search_half_across_mm = 8.0;///< search window half-size across the face, mm
  double search_half_along_mm = 8.0; ///< search window half-size along the billet, mm
  double h1 = 0.5;                   ///< Eq. 3 threshold on the distance of unit descriptors
  /// The matched position is then refined by a finer descriptor of the same patch:
  /// refine_grid x refine_grid subdivisions (0 = off), searched within refine_half_mm of the
  /// match (0: off; a finer nearest on the search's edge keeps the coarse
  /// position). Eq. 3 and h1 decide the match on the coarse D, which is the more robust to lighting
  /// and view; its 3 mm cells change little for a shift of a sample, so its minimum is flat and
  /// its position noisy (0.2-0.27 mm sd across on the twin). The fine cells' minimum is sharp.
  int refine_grid = 8;
  double refine_half_mm = 1.2;
  double min_valid_fraction = 0.9;   ///< share of a patch's samples that must be present
  int depth_radius_px = 2;           ///< neighbourhood whose local plane gives the depth, pixels
  int min_depth_samples = 6;         ///< valid depths needed there, else the face plane is used

  std::string validate() const;      ///< empty when valid, else what is wrong, naming the field
  double patchMm() const { return grid * cell_mm; }
};

/// D = {d_1 .. d_n}, flattened (cos, sin) pairs, unit length. `fine` is the same patch's D at
/// refine_grid x refine_grid subdivisions (empty when the refinement is off), for the match's
/// position only.
struct Descriptor {
  std::vector<float> values;
  int grid = 0;
  int harmonic_m = 0;
  std::vector<float> fine;
  int fine_grid = 0;
};

/// Euclidean distance of Eq. 3; infinity when the two are not comparable.
double descriptorDistance(const Descriptor& a, const Descriptor& b);

/// Samples on the face at `pitch_mm`; NaN where the source had nothing.
struct FaceGrid {
  int cols = 0;         ///< along `across`
  int rows = 0;         ///< along `along`
  double pitch_mm = 0;
  std::vector<float> values;  ///< row-major

  float at(int col, int row) const { return values[static_cast<size_t>(row) * cols + col]; }
  /// Centre sample, in grid coordinates.
  double centreCol() const { return 0.5 * (cols - 1); }
  double centreRow() const { return 0.5 * (rows - 1); }
};

/// How a 2D camera's pixels sit on the face: pixel (col, row) of the face point `across_mm`,
/// `along_mm` from the grid's centre is (col0 + dcol_dacross * across + dcol_dalong * along,
/// row0 + drow_dacross * across + drow_dalong * along).
struct FaceToImage {
  double col0 = 0.0, row0 = 0.0;
  double dcol_dacross = 10.0, dcol_dalong = 0.0;
  double drow_dacross = 0.0, drow_dalong = 10.0;
};

/// A square-view 2D camera frame (Mono8 or Mono16) resampled around a point: each sample is the
/// mean of the pixels in its footprint. cols x rows samples centred on the mapping's origin.
FaceGrid sampleImage(const cv::Mat& image, const FaceToImage& map, int cols, int rows,
                     double pitch_mm);

/// The face plane seen by the 3D camera: the face point (across, along) mm from `origin` is
/// origin + across * axis_across + along * axis_along (camera frame, m), projected through the
/// intrinsics and sampled bilinearly from `intensity` (Mono8, Mono16 or float).
struct FacePlaneView {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis_across = Eigen::Vector3d::UnitX();  ///< unit, in the face plane
  Eigen::Vector3d axis_along = -Eigen::Vector3d::UnitY();  ///< unit, in the face plane
  Eigen::Vector3d pointAt(double across_mm, double along_mm) const {
    return origin + 1e-3 * (across_mm * axis_across + along_mm * axis_along);
  }
};
FaceGrid sampleOblique(const cv::Mat& intensity, const PinholeIntrinsics& intrinsics,
                       const FacePlaneView& view, int cols, int rows, double pitch_mm);

/// D at the grid's centre; empty when the patch leaves the grid, lacks samples or has no
/// texture at all (why in `note`).
std::optional<Descriptor> computeDescriptor(const FaceGrid& grid, const DescriptorConfig& config,
                                            std::string* note = nullptr);

/// Samples needed per side for a descriptor patch (what callers pass to sampleImage).
int patchSamples(const DescriptorConfig& config);
/// Samples needed per side for the search region (window plus patch).
int searchSamplesAcross(const DescriptorConfig& config);
int searchSamplesAlong(const DescriptorConfig& config);

/// Result of searching a region for the best match (Eq. 3).
struct DescriptorMatch {
  bool matched = false;        ///< best distance <= h1
  std::string message;         ///< why not, when !matched
  double distance = 0.0;       ///< best Eq. 3 distance
  double second_distance = 0.0;///< best distance outside the best's neighbourhood
  /// The coarse nearest lies on the first or last row of the window along: the true minimum may
  /// lie beyond it, so the match's place along is not to be trusted.
  bool on_window_edge_along = false;
  double across_mm = 0.0;      ///< offset of the best match from the region's centre, sub-pixel
  double along_mm = 0.0;
  int candidates = 0;          ///< positions evaluated
  bool refined = false;        ///< position from the fine descriptor (refine_grid)
  double coarse_across_mm = 0.0;  ///< the coarse match's position, before the refinement
  double coarse_along_mm = 0.0;
};

/// Evaluates D at every sample of the window around the region's centre, takes the nearest to
/// `reference`, refines it to sub-sample precision by a parabola through the distances. When
/// the reference has a fine D and the match holds, the position is that of the fine D's nearest
/// within refine_half_mm, refined the same way.
DescriptorMatch matchDescriptor(const Descriptor& reference, const FaceGrid& region,
                                const DescriptorConfig& config);

/// The baseline: OpenCV's SIFT descriptor (128-D, orientation fixed along the face) at the centre
/// of `patch` and at every window position of `region`, matched by the same nearest rule with
/// sub-sample refinement. `matched` uses h1_sift on L2-normalised SIFT vectors.
DescriptorMatch matchSiftBaseline(const FaceGrid& patch, const FaceGrid& region,
                                  const DescriptorConfig& config, double h1_sift = 0.55);

/// P_sif (Eq. 3) for one flaw in a 3D frame: the region sampled on the fitted face plane around
/// P_proj, matched against D_2d, the matched point's 3D position taken from the depth.
struct DescriptorLocation {
  bool ok = false;
  std::string message;
  DescriptorMatch match;
  Eigen::Vector3d point_cam_m = Eigen::Vector3d::Zero();  ///< P_sif
  Eigen::Vector3d plane_point_m = Eigen::Vector3d::Zero();///< the matched point on the plane
  bool from_depth = false;     ///< point from measured depth (else from the plane)
};
DescriptorLocation locateByDescriptor(const Descriptor& d2d, const FacePlaneView& view,
                                      const cv::Mat& intensity, const PointCloud& cloud,
                                      const DescriptorConfig& config);

}  // namespace billetmark::pipeline
