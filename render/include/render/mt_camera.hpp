#pragma once
// The 2D magnetic-particle-testing (MT) cameras: one per upper face, looking square onto it
// under UV light. Configuration, output image and ground truth. Rendering: renderer.hpp.
//
// Camera frame (OpenCV convention): x to the right along image columns u, y down along rows v,
// z the optical axis. Pixel centres at integer (u, v). Projection of a camera-frame point p:
//   x = p.x / p.z, y = p.y / p.z, r^2 = x^2 + y^2, f = 1 + k1 r^2 + k2 r^4,
//   u = fx * f * x + cx, v = fy * f * y + cy.
// defaultMtCamera() mounts it so that columns grow with the face's across_m (x_2d of Eq. 5 with
// the default reference edge) and rows grow with the distance behind the head (the head enters
// at the top of the image), which makes x_cam = across direction, z_cam = -face normal.
//
// Defaults (GO-2401M class: 1936 x 1216, 5.86 um pixels, 25 mm lens, 0.40 m from the face):
// fx = fy = 25 / 0.00586 = 4266.2 px, so 0.0938 mm per pixel on the face: 181.5 mm across
// (the 140 mm face plus 20.8 mm either side) and 114.0 mm along travel per frame.
//
// Radiometry: a surface point of relative radiance R (1 = a flaw of contrast 1 under nominal UV
// irradiance, scene_state.hpp) gives a pixel the mean signal
//   e = R * E_uv * V * sensitivity_e_per_s * exposure_s   electrons,
// with E_uv the UV irradiance relative to its value at the optical axis (1 when
// uv_nonuniformity_enabled is false) and V the vignetting (1 when vignetting_enabled is false).
// Shot noise (Poisson, drawn as a Gaussian of variance e) and read noise (Gaussian, read_noise_e)
// are added; the signal is clipped at full_well_e; the output is
//   DN = clamp(round(e * K + black_level_dn), 0, 2^bit_depth - 1),
//   K  = (2^bit_depth - 1) / full_well_e * 10^(gain_db / 20).
// With the defaults a contrast-1 flaw reads 0.6 * 255 = 153 DN above the black level in Mono8.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "render/scene_state.hpp"
#include "sim/analytic_cloud.hpp"
#include "sim/scene.hpp"

namespace billetmark::render {

enum class PixelFormat : std::uint8_t { kMono8 = 0, kMono16 = 1 };

/// A UV lamp beside the camera. Irradiance at a surface point: relative_power * cos^beam_exponent
/// of the angle off the lamp's aim * cos(incidence) / distance^2, summed over the lamps and
/// divided by the same sum at the optical axis' point at aim_distance_m.
struct UvLamp {
  Eigen::Vector3d position_cam_m = Eigen::Vector3d(0.0, -0.10, 0.0);  ///< in the camera frame, m
  double beam_exponent = 4.0;   ///< cos^n beam profile about the aim direction
  double relative_power = 1.0;  ///< > 0
};

/// Configuration of one MT camera.
struct MtCameraConfig {
  std::string name = "CA";  ///< for messages
  /// Pinhole part; default 1936 x 1216, fx = fy = 4266.2 px, centred principal point.
  sim::CameraIntrinsics intrinsics{1936, 1216, 4266.2, 4266.2, 967.5, 607.5};
  double k1 = -0.05;  ///< radial distortion, r^2 coefficient (normalized coordinates)
  double k2 = 0.0;    ///< radial distortion, r^4 coefficient
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();  ///< camera pose in W
  double near_clip_m = 0.05;  ///< nothing nearer than this (along z) is drawn, m

  PixelFormat format = PixelFormat::kMono8;  ///< Mono8 or Mono16 (LSB-aligned values)
  int bit_depth = 8;          ///< ADC bits: 8 for Mono8; 8..16 for Mono16 (12 typical)
  double exposure_s = 0.5e-3;  ///< exposure time, s (motion blur is not modelled)
  double gain_db = 0.0;        ///< analog gain, dB (0 dB: the full well maps to full scale)
  double full_well_e = 32000.0;  ///< pixel saturation, electrons
  double sensitivity_e_per_s = 3.84e7;  ///< electrons per second for radiance 1 at E_uv = 1
  double black_level_dn = 2.0;  ///< offset added to every pixel, output DN
  bool shot_noise_enabled = true;   ///< Poisson photon noise
  bool read_noise_enabled = true;   ///< Gaussian read noise
  double read_noise_e = 6.5;        ///< read noise standard deviation, electrons

  bool uv_nonuniformity_enabled = true;  ///< irradiance from the lamps (else uniform, E_uv = 1)
  std::vector<UvLamp> uv_lamps{UvLamp{}, UvLamp{Eigen::Vector3d(0.0, 0.10, 0.0), 4.0, 1.0}};
  double uv_aim_distance_m = 0.40;  ///< the lamps aim at the optical axis' point this far, m
  bool vignetting_enabled = true;     ///< V = 1 - vignetting_corner_falloff * (r / r_corner)^2
  double vignetting_corner_falloff = 0.25;  ///< brightness lost in the image corners, 0..1

  double mesh_step_m = 0.01;  ///< tessellation of decals along their length (distortion, shading per vertex), m;
                              ///< billets use SurfaceAppearance::texture_mesh_step_m

  /// Empty when valid; otherwise every problem, each naming its field, "; "-separated.
  std::string validate() const;
};

/// Ground truth of one flaw in an image.
struct FlawTruthPx {
  int billet_index = 0;   ///< into SceneState::billets
  int flaw_id = 0;        ///< FlawLine::id
  sim::BilletFace face = sim::BilletFace::kA;
  double along_begin_m = 0.0;  ///< visible part of the flaw's centre line, behind the head, m
  double along_end_m = 0.0;
  std::vector<Eigen::Vector2d> centre_px;  ///< its centre line in pixels (u, v), 1 mm steps, ends included
  std::vector<std::vector<Eigen::Vector2d>> lit_px;  ///< the fluorescing dashes (all of it if continuous)
  double width_px = 0.0;  ///< indication width at the line's middle, pixels
};

enum class IndicationKind : std::uint8_t { kScratch = 0, kClump = 1, kSpeck = 2 };

/// Ground truth of one false indication in an image.
struct IndicationTruthPx {
  IndicationKind kind = IndicationKind::kScratch;
  int billet_index = 0;
  sim::BilletFace face = sim::BilletFace::kA;
  Eigen::Vector2d surface_m = Eigen::Vector2d::Zero();  ///< centre (perimeter_m, along_m)
  Eigen::Vector2d centre_px = Eigen::Vector2d::Zero();  ///< centre in the image
  std::vector<Eigen::Vector2d> polyline_px;             ///< scratches: end to end
  double size_m = 0.0;  ///< scratch length, clump or speck diameter, m
};

/// One MT frame.
struct MtImage {
  std::string error;  ///< empty on success; else why nothing was rendered
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::kMono8;
  int bit_depth = 8;
  std::vector<std::uint8_t> mono8;    ///< row-major (v * width + u), when Mono8
  std::vector<std::uint16_t> mono16;  ///< row-major, values in [0, 2^bit_depth - 1], when Mono16
  sim::CameraIntrinsics intrinsics;   ///< as rendered
  double k1 = 0.0;
  double k2 = 0.0;
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();  ///< the pose used
  std::uint64_t frame_seed = 0;
  std::vector<FlawTruthPx> flaws;                ///< every flaw with a visible part
  std::vector<IndicationTruthPx> indications;   ///< every false indication in view (not corner glow)

  /// Pixel value as a number (either format); 0 outside the image.
  int at(int u, int v) const;
};

/// Projects a camera-frame point with the model above; false if behind the camera (z <= 0).
bool projectMt(const MtCameraConfig& camera, const Eigen::Vector3d& p_cam, Eigen::Vector2d& px);

/// The camera of `face` on the default line: square onto the nominal face, optical axis through
/// the face's centre line at Y = line.mt_station_y_m, line.mt_standoff_m away. Name "CA" / "CB".
MtCameraConfig defaultMtCamera(sim::BilletFace face, const LineLayout& line = {});

/// Millimetres per pixel on the face at the optical axis (standoff / fx).
double mtMillimetresPerPixel(const MtCameraConfig& camera, double standoff_m);

}  // namespace billetmark::render
