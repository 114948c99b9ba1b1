#pragma once
// Analytic ray-cast generator of 3D-camera depth frames: a square billet carried ridge-up over
// V-rollers and a floor, seen by the structured-light camera C3 from above, with switchable
// sensor effects. Exact ground truth (face planes, edges at y_3d = 0, ridge, per-pixel surface)
// comes with every frame, so face extraction can be checked against it.
//
// Depends on Eigen only. SI inside: metres, radians, double.
//
// Conventions (see shared/DESIGN.md, "Units and frames"):
// - Camera C3: x_3d = -X_world, y_3d = +Y_world (along travel), z_3d = -Z_world (down, the
//   optical axis). Pinhole: pixel (u = column, v = row), integer u, v at pixel centres, ray
//   direction ((u - cx) / fx, (v - cy) / fy, 1); depth is z_3d, not the length along the ray.
// - Nominal billet: axis parallel to y_3d, ridge (top corner) at x_3d = 0, z_3d = ridge_depth_m,
//   diagonals of the square vertical and horizontal, sharp corners. Face A is the upper face on
//   the -x_3d side (outward normal (-1, 0, -1) / sqrt 2), face B the one on +x_3d ((1, 0, -1) /
//   sqrt 2). Centre axis point c0 = nominal ridge + (0, 0, L / sqrt 2), at y_3d = 0.
// - Pose offset, about c0: first roll by roll_rad about world +Y (right-handed), then yaw by
//   yaw_rad about world +Z, then translate by lateral_m along world +X and height_m along world
//   +Z. In camera coordinates a point p of the nominal billet goes to
//       p' = c0 + Rz(yaw) Ry(roll) (p - c0) + (-lateral_m, 0, -height_m)
//   with (c = cos, s = sin; world +Y = cam +y, world +X = cam -x, world +Z = cam -z)
//       Ry(phi) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]   (world rotation about +Y)
//       Rz(psi) = [[c, s, 0], [-s, c, 0], [0, 0, 1]]   (world rotation about +Z)
//   So positive roll turns the ridge toward -x_3d (world +X), positive yaw turns the billet axis
//   toward +x_3d at +y_3d, positive lateral moves it to -x_3d, positive height to smaller z_3d.
// - Rollers: each an extruded (not revolved) V profile spanning a y_3d interval. The 90 degree
//   groove's walls are coplanar with the NOMINAL billet's two lower faces and rise to a flat
//   flange top flange_height_m above the nominal side corners, out to |x_3d| = roller half
//   width; the solid reaches down to the floor depth. Rollers never move with the pose offset.
// - Floor: the plane z_3d = floor_depth_m.

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace billetmark::sim {

/// Pinhole intrinsics of an organized depth frame.
struct CameraIntrinsics {
  int width = 1920;       ///< image width, pixels (columns, u)
  int height = 1200;      ///< image height, pixels (rows, v)
  double fx_px = 1400.0;  ///< focal length along u, pixels
  double fy_px = 1400.0;  ///< focal length along v, pixels
  double cx_px = 959.5;   ///< principal point u, pixels ((width - 1) / 2 = centred)
  double cy_px = 599.5;   ///< principal point v, pixels ((height - 1) / 2 = centred)
};

/// Intrinsics of width x height with the given focal lengths and a centred principal point.
CameraIntrinsics centredIntrinsics(int width, int height, double fx_px, double fy_px);

/// A centred width x height window of `full`: same focal lengths, so the same pixel pitch on the
/// billet (1400 px at 0.55 m: about 0.39 mm), smaller field of view. Principal point shifted.
CameraIntrinsics croppedIntrinsics(const CameraIntrinsics& full, int width, int height);

/// `full` resampled to width x height: same field of view, focal lengths and principal point
/// scaled by the size ratios (pixel-centre convention: c' = (c + 0.5) * scale - 0.5).
CameraIntrinsics resampledIntrinsics(const CameraIntrinsics& full, int width, int height);

/// Back-projects pixel (u, v) at depth z_3d = depth_m to a camera-frame point.
Eigen::Vector3d pointFromDepth(const CameraIntrinsics& intrinsics, double u, double v,
                               double depth_m);

/// One V-roller, an extruded groove profile spanning [centre_y_m - length_m / 2,
/// centre_y_m + length_m / 2] along y_3d.
struct RollerPlacement {
  double centre_y_m = 0.15;  ///< roller centre along y_3d, m
  double length_m = 0.25;    ///< roller extent along y_3d, m
};

/// Scene, camera and sensor-model configuration.
struct AnalyticSceneConfig {
  CameraIntrinsics camera;           ///< intrinsics and frame size of the 3D camera
  double billet_width_m = 0.140;     ///< side L of the square billet, m
  double ridge_depth_m = 0.55;       ///< z_3d of the nominal ridge, m
  bool billet_head_enabled = false;  ///< false: infinite prism; true: ends at a head face
  double billet_head_y_m = 0.30;     ///< head face: axis distance from c0 (+y_3d side), m
  std::vector<RollerPlacement> rollers{RollerPlacement{}};  ///< V-rollers (may be empty)
  double flange_height_m = 0.020;     ///< flange top above the nominal side corners, m
  double roller_half_width_m = 0.25;  ///< roller extent either side of x_3d = 0, m
  bool floor_enabled = true;          ///< whether the floor plane returns depth
  double floor_depth_m = 1.5;         ///< z_3d of the floor plane (and roller bottoms), m
  double min_range_m = 0.2;           ///< nearer true depths give no return, m
  double max_range_m = 3.0;           ///< farther true depths give no return, m

  bool noise_enabled = true;                    ///< Gaussian depth noise on valid pixels
  double noise_sigma_m = 1.0e-4;                ///< depth noise standard deviation, m
  bool noise_grows_with_depth_squared = false;  ///< sigma(z) = sigma * (z / ridge_depth_m)^2
  double quantization_step_m = 0.0;             ///< depth rounded to multiples of this, m; 0 = off
  bool dropout_enabled = true;                  ///< random loss of valid pixels
  double dropout_fraction = 0.05;               ///< share of valid pixels lost, 0..1
  bool grazing_dropout_enabled = true;          ///< no return where incidence exceeds the angle
  double grazing_angle_rad = 1.3962634015954636;  ///< max incidence with a return, rad (80 deg)
  bool flying_pixels_enabled = true;              ///< mixed depths at depth discontinuities
  double flying_jump_threshold_m = 0.010;  ///< 4-neighbourhood depth span that counts as an edge, m
  double flying_probability = 0.5;         ///< chance an edge pixel gets a mixed depth, 0..1
  bool outliers_enabled = true;            ///< speckle outliers at random depths
  double outlier_fraction = 0.01;          ///< share of valid pixels replaced, 0..1
  double outlier_min_depth_m = 0.3;        ///< outlier depths are uniform from this, m
  double outlier_max_depth_m = 1.2;        ///< ... up to this, m

  bool keep_ground_truth = true;  ///< fill the per-pixel truth images of AnalyticCloud

  /// Empty when valid; otherwise every problem found, each naming its field, "; "-separated.
  std::string validate() const;
};

/// `config` with every sensor effect off (noise, quantization, dropouts, flying pixels,
/// outliers): depth is then the exact ray-cast depth rounded to float.
AnalyticSceneConfig withoutSensorEffects(AnalyticSceneConfig config);

/// Billet pose relative to nominal; see the conventions at the top of this file.
struct BilletPoseOffset {
  double roll_rad = 0.0;   ///< about world +Y through the centre axis, rad; |roll| < pi/4
  double yaw_rad = 0.0;    ///< about world +Z through the centre axis point, rad; |yaw| < pi/2
  double lateral_m = 0.0;  ///< along world +X (camera -x_3d), m
  double height_m = 0.0;   ///< along world +Z (camera -z_3d), m
};

/// Empty when the pose can be rendered; otherwise what is wrong, naming the field.
std::string validatePose(const BilletPoseOffset& pose);

/// Organized depth frame, as the 3D camera delivers it (in metres, before any Z16 scaling).
struct DepthFrame {
  CameraIntrinsics intrinsics;
  std::vector<float> depth_m;  ///< row-major (index v * width + u), z_3d in m, NaN = no return
};

/// Exact, noise-free geometry of one face, camera frame.
struct FaceTruth {
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();  ///< unit, outward (toward the camera, z < 0)
  double offset_m = 0.0;                             ///< plane: normal.dot(p) + offset_m = 0, m
  Eigen::Vector3d xmin_at_y0 = Eigen::Vector3d::Zero();  ///< face edge point on y_3d = 0, smaller x
  Eigen::Vector3d xmax_at_y0 = Eigen::Vector3d::Zero();  ///< face edge point on y_3d = 0, larger x
};

/// What the noise-free ray through a pixel hits first.
enum class SurfaceLabel : std::uint8_t {
  kNone = 0,         ///< nothing, or outside [min_range_m, max_range_m]
  kFaceA = 1,        ///< billet upper face A (-x_3d side)
  kFaceB = 2,        ///< billet upper face B (+x_3d side)
  kBilletLower = 3,  ///< one of the billet's two lower faces (visible only at large poses)
  kBilletHead = 4,   ///< the billet's head face (billet_head_enabled)
  kRoller = 5,       ///< any surface of a V-roller
  kFloor = 6,        ///< the floor plane
};

/// Bits of AnalyticCloud::effects: which sensor effect changed a pixel.
enum PixelEffect : std::uint8_t {
  kEffectGrazingDropout = 1,  ///< no return: incidence above grazing_angle_rad
  kEffectDropout = 2,         ///< no return: random dropout
  kEffectFlying = 4,          ///< depth mixed across a discontinuity
  kEffectOutlier = 8,         ///< depth replaced by a speckle outlier
};

struct AnalyticCloud {
  std::string error;  ///< empty on success; else why nothing was rendered
  DepthFrame frame;   ///< the sensor's output, effects applied
  FaceTruth face_a;   ///< exact plane and y_3d = 0 edges of face A
  FaceTruth face_b;   ///< exact plane and y_3d = 0 edges of face B
  Eigen::Vector3d ridge_at_y0 = Eigen::Vector3d::Zero();       ///< ridge line on y_3d = 0, m
  Eigen::Vector3d ridge_direction = Eigen::Vector3d::UnitY();  ///< billet axis, unit, y > 0
  Eigen::Vector3d centre_at_y0 = Eigen::Vector3d::Zero();      ///< centre axis on y_3d = 0, m
  BilletPoseOffset pose;                                       ///< the pose offset rendered
  // Per-pixel ground truth, row-major like frame.depth_m; empty unless keep_ground_truth.
  std::vector<double> ideal_depth_m;  ///< exact ray-cast z_3d, m; NaN = no surface in range
  std::vector<SurfaceLabel> surface;  ///< what the noise-free ray hit
  std::vector<std::uint8_t> effects;  ///< PixelEffect bits applied to the pixel
};

/// Ray-casts one frame. Deterministic: the same config, pose and seed give bit-identical depth
/// on one platform and build (std::mt19937_64, fully specified by the standard, with this file's
/// own distributions; the Gaussian noise uses the C library's std::log, which may differ in the
/// last bit between C libraries). Each effect draws from its own stream, a fixed number of values
/// per pixel of a set fixed by the geometry, so switching one effect does not change the
/// realisation of another. Order per pixel: range gate, flying pixel, grazing dropout, noise,
/// dropout or outlier, quantization. On an invalid config or pose: `error` set, frame empty.
AnalyticCloud renderAnalyticCloud(const AnalyticSceneConfig& config, const BilletPoseOffset& pose,
                                  std::uint64_t seed);

/// The same, into `out`, reusing its buffers: for loops that render many frames (saves
/// allocating and page-faulting ~30 MB per full-resolution frame). Every field is overwritten.
void renderAnalyticCloud(const AnalyticSceneConfig& config, const BilletPoseOffset& pose,
                         std::uint64_t seed, AnalyticCloud& out);

}  // namespace billetmark::sim
