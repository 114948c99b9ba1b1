#pragma once
// The structured-light 3D camera C3: organized depth (Z16 + depth scale) from the rendered depth
// buffer, linearized through the intrinsics, with a structured-light error model, and an aligned
// Mono8 intensity image under the camera's own light. Rendering: renderer.hpp.
//
// Camera frame and intrinsics: as sim/analytic_cloud.hpp. z_3d is the optical axis (down on the
// default line), y_3d along travel, x_3d = -X_W; pixel (u, v) at integer centres, ray
// ((u - cx) / fx, (v - cy) / fy, 1); depth is z_3d, not the range along the ray.
//
// Depth scale: Z16 unit 0.1 mm by default (depth_scale_m = 1e-4): 6.55 m of range, a rounding
// error of 0.029 mm RMS, well under the sensor noise at 0.55 m (0.1 mm). Z16 = 0 is no return.
//
// Error model, per pixel in this order (each effect switchable, each drawing from its own
// counter-based stream keyed by frame seed and pixel, so switching one does not move another):
//   range gate [min_range_m, max_range_m];
//   flying pixels: where the 4-neighbourhood's noise-free depths span more than
//     flying_jump_threshold_m, with flying_probability a depth mixed uniformly between them;
//   grazing dropout: no return where the camera's or the projector's incidence exceeds
//     grazing_angle_rad;
//   projector shadow: no return where the projector (offset by projector_offset_cam_m, a second
//     depth pass from its viewpoint) does not see the point;
//   noise: Gaussian, sigma = noise_sigma_m * (z / noise_reference_depth_m)^2 (times
//     wet_noise_factor in a wet patch);
//   random dropout (dropout_fraction), wet-patch dropout (wet_dropout_probability), speckle
//     outliers (outlier_fraction, depth uniform on [outlier_min_depth_m, outlier_max_depth_m]);
//   disparity quantization: 1 / z rounded to multiples of quantization_step_m / reference^2, so
//     depth takes fixed levels quantization_step_m * (z / reference)^2 apart;
//   Z16 rounding (always; depth beyond 65535 units is no return).
// Intensity: the camera's own light is the projector's uniform illumination, so its shadow is
// the projector's: (ambient + Lambert cos(incidence) * (reference depth / distance)^2 where the
// projector sees the point) * albedo * surface texture * intensity_gain * 255; chalk bright, each
// flaw's crack faintly dark (the particles were washed off), wet patches darker; Gaussian noise;
// Mono8.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "render/mt_camera.hpp"
#include "render/scene_state.hpp"
#include "sim/analytic_cloud.hpp"

namespace billetmark::render {

/// Configuration of the 3D camera.
struct DepthCameraConfig {
  std::string name = "C3";  ///< for messages
  sim::CameraIntrinsics intrinsics;  ///< default 1920 x 1200, fx = fy = 1400 px, centred
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();  ///< camera pose in W
  double depth_scale_m = 1.0e-4;  ///< metres per Z16 unit
  double min_range_m = 0.2;       ///< nearer depths give no return, m
  double max_range_m = 3.0;       ///< farther depths give no return, m

  Eigen::Vector3d projector_offset_cam_m = Eigen::Vector3d(0.12, 0.0, 0.0);  ///< baseline, m
  int shadow_map_width = 1280;    ///< projector depth pass resolution (fitted to the camera's view)
  int shadow_map_height = 960;
  double shadow_bias_m = 0.0015;  ///< depth tolerance of the projector-visibility test, m

  bool noise_enabled = true;                 ///< depth noise
  double noise_sigma_m = 1.0e-4;             ///< sigma at the reference depth, m
  double noise_reference_depth_m = 0.55;     ///< depth of noise_sigma_m (and quantization_step_m), m
  bool quantization_enabled = true;          ///< disparity quantization (Z16 rounding is always on)
  double quantization_step_m = 5.0e-5;       ///< step at the reference depth, grows with z^2, m
  bool grazing_dropout_enabled = true;       ///< no return at grazing incidence
  double grazing_angle_rad = 1.3962634015954636;  ///< 80 deg, camera or projector incidence
  bool shadow_dropout_enabled = true;        ///< no return in the projector's shadow
  bool dropout_enabled = true;               ///< random loss of returns
  double dropout_fraction = 0.01;            ///< share of returns lost, 0..1
  bool flying_pixels_enabled = true;         ///< mixed depths at depth edges
  double flying_jump_threshold_m = 0.010;    ///< 4-neighbourhood span that counts as an edge, m
  double flying_probability = 0.5;           ///< chance an edge pixel gets a mixed depth, 0..1
  bool outliers_enabled = true;              ///< speckle outliers
  double outlier_fraction = 0.002;           ///< share of returns replaced, 0..1
  double outlier_min_depth_m = 0.3;          ///< m
  double outlier_max_depth_m = 1.2;          ///< m
  bool wet_patches_enabled = true;           ///< the billets' WetPatches degrade the data
  double wet_dropout_probability = 0.6;      ///< chance a wet pixel gives no return, 0..1
  double wet_noise_factor = 4.0;             ///< depth noise multiplier in a wet patch, >= 1

  double intensity_gain = 1.6;        ///< DN per unit of (irradiance * albedo), times 255
  double ambient = 0.04;              ///< irradiance that reaches shadows, relative
  bool intensity_noise_enabled = true;
  double intensity_noise_dn = 1.5;    ///< Gaussian noise of the intensity image, DN

  double mesh_step_m = 0.01;  ///< tessellation of decals along their length, m (billets: SurfaceAppearance::texture_mesh_step_m)
  bool keep_truth = false;    ///< fill DepthCapture's per-pixel truth images
  int worker_threads = 2;     ///< CPU threads for the error model, >= 1

  std::string validate() const;
};

/// `config` with every error effect off (noise, quantization, dropouts of every kind, flying
/// pixels, outliers, wet patches, intensity noise): depth is the linearized depth buffer rounded
/// to Z16.
DepthCameraConfig withoutDepthEffects(DepthCameraConfig config);

/// The 3D camera on the default line: line.depth_height_m above the nominal ridge at
/// Y = line.depth_station_y_m, z_3d down, y_3d along travel, x_3d = -X_W.
DepthCameraConfig defaultDepthCamera(const LineLayout& line = {});

/// What the noise-free ray through a pixel hits first (numbering as sim::SurfaceLabel, plus the
/// billet's rounded corners).
enum class DepthSurface : std::uint8_t {
  kNone = 0,
  kFaceA = 1,         ///< flat part of face A
  kFaceB = 2,         ///< flat part of face B
  kBilletLower = 3,   ///< flat part of a lower face
  kBilletEnd = 4,     ///< the head or tail face
  kRoller = 5,
  kFloor = 6,
  kBilletCorner = 7,  ///< a rounded corner (ridge included)
};

/// Bits of DepthCapture::effects (the first four as sim::PixelEffect).
enum DepthEffect : std::uint8_t {
  kDepthGrazingDropout = 1,
  kDepthDropout = 2,
  kDepthFlying = 4,
  kDepthOutlier = 8,
  kDepthShadowDropout = 16,
  kDepthWet = 32,          ///< in a wet patch (noise raised)
  kDepthWetDropout = 64,   ///< lost in a wet patch
};

/// One 3D frame.
struct DepthCapture {
  std::string error;  ///< empty on success; else why nothing was rendered
  sim::CameraIntrinsics intrinsics;
  double depth_scale_m = 1.0e-4;
  std::vector<std::uint16_t> depth_z16;  ///< row-major (v * width + u), 0 = no return
  std::vector<std::uint8_t> intensity;   ///< Mono8, aligned with depth
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();  ///< the pose used
  std::uint64_t frame_seed = 0;
  std::vector<FlawTruthPx> flaws;  ///< flaws (their cracks) in view, pixel polylines
  // Per-pixel truth, row-major; empty unless keep_truth.
  std::vector<float> ideal_depth_m;    ///< linearized depth buffer, before any effect; NaN = none
  std::vector<DepthSurface> surface;   ///< what was hit
  std::vector<std::uint8_t> effects;   ///< DepthEffect bits

  /// Depth of pixel (u, v) in metres, NaN for no return or outside the image.
  double depthAt(int u, int v) const;
  /// The depth as sim::DepthFrame (float metres, NaN = no return), for code written against it.
  sim::DepthFrame toDepthFrame() const;
  /// Camera-frame point of pixel (u, v), or false when there is no return.
  bool pointAt(int u, int v, Eigen::Vector3d& p_cam) const;
};

}  // namespace billetmark::render
