#include <algorithm>
#include <cmath>
#include <limits>

#include "camera_model.hpp"
#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"
#include "validate_util.hpp"

namespace billetmark::render {
namespace {

constexpr int kMaxSide = 16384;  // llvmpipe's largest render target
constexpr double kPi = 3.14159265358979323846;

void intrinsicsProblems(detail::Problems& p, const sim::CameraIntrinsics& k, const std::string& n) {
  p.require(k.width >= 1 && k.width <= kMaxSide,
            n + ".width must be in [1, " + std::to_string(kMaxSide) + "]");
  p.require(k.height >= 1 && k.height <= kMaxSide,
            n + ".height must be in [1, " + std::to_string(kMaxSide) + "]");
  p.positive(k.fx_px, n + ".fx_px");
  p.positive(k.fy_px, n + ".fy_px");
  p.finite(k.cx_px, n + ".cx_px");
  p.finite(k.cy_px, n + ".cy_px");
}

bool intrinsicsOk(const sim::CameraIntrinsics& k) {
  detail::Problems p;
  intrinsicsProblems(p, k, "k");
  return p.str().empty();
}

}  // namespace

// ---- MT camera ---------------------------------------------------------------------------------

std::string MtCameraConfig::validate() const {
  detail::Problems p;
  intrinsicsProblems(p, intrinsics, "intrinsics");
  p.finite(k1, "k1");
  p.finite(k2, "k2");
  if (std::isfinite(k1) && std::isfinite(k2) && intrinsicsOk(intrinsics)) {
    const double rd = detail::RadialDistortion::cornerRadius(intrinsics);
    const double ru = detail::RadialDistortion::undistortRadius(k1, k2, rd);
    p.require(std::isfinite(ru) && ru > 0.0,
              "k1, k2: the distortion folds over inside the image (r_d(r) is not increasing up to "
              "the image corners)");
  }
  p.pose(T_world_camera, "T_world_camera");
  p.positive(near_clip_m, "near_clip_m");
  if (format == PixelFormat::kMono8) {
    p.require(bit_depth == 8, "bit_depth must be 8 for Mono8");
  } else if (format == PixelFormat::kMono16) {
    p.require(bit_depth >= 8 && bit_depth <= 16, "bit_depth must be in [8, 16] for Mono16");
  } else {
    p.require(false, "format must be Mono8 or Mono16");
  }
  p.positive(exposure_s, "exposure_s");
  p.require(std::isfinite(gain_db) && gain_db >= -20.0 && gain_db <= 48.0,
            "gain_db must be in [-20, 48]");
  p.positive(full_well_e, "full_well_e");
  p.positive(sensitivity_e_per_s, "sensitivity_e_per_s");
  const int bits = std::clamp(bit_depth, 1, 16);
  p.require(std::isfinite(black_level_dn) && black_level_dn >= 0.0 &&
                black_level_dn < static_cast<double>((1 << bits) - 1),
            "black_level_dn must be in [0, 2^bit_depth - 1)");
  p.nonNegative(read_noise_e, "read_noise_e");
  if (uv_nonuniformity_enabled) {
    p.require(!uv_lamps.empty(), "uv_lamps must not be empty when uv_nonuniformity_enabled");
  }
  for (std::size_t i = 0; i < uv_lamps.size(); ++i) {
    const std::string n = "uv_lamps[" + std::to_string(i) + "]";
    p.require(uv_lamps[i].position_cam_m.allFinite(), n + ".position_cam_m must be finite");
    p.nonNegative(uv_lamps[i].beam_exponent, n + ".beam_exponent");
    p.positive(uv_lamps[i].relative_power, n + ".relative_power");
  }
  p.positive(uv_aim_distance_m, "uv_aim_distance_m");
  p.require(std::isfinite(vignetting_corner_falloff) && vignetting_corner_falloff >= 0.0 &&
                vignetting_corner_falloff < 1.0,
            "vignetting_corner_falloff must be in [0, 1)");
  p.require(std::isfinite(mesh_step_m) && mesh_step_m >= 1e-4 && mesh_step_m <= 0.1,
            "mesh_step_m must be in [1e-4, 0.1]");
  return p.str();
}

bool projectMt(const MtCameraConfig& camera, const Eigen::Vector3d& p_cam, Eigen::Vector2d& px) {
  if (!(p_cam.z() > 0.0)) return false;
  const detail::RadialDistortion d =
      detail::RadialDistortion::forCamera(camera.intrinsics, camera.k1, camera.k2);
  const Eigen::Vector2d xy = d.apply(Eigen::Vector2d(p_cam.x() / p_cam.z(), p_cam.y() / p_cam.z()));
  px = Eigen::Vector2d(camera.intrinsics.fx_px * xy.x() + camera.intrinsics.cx_px,
                       camera.intrinsics.fy_px * xy.y() + camera.intrinsics.cy_px);
  return true;
}

MtCameraConfig defaultMtCamera(sim::BilletFace face, const LineLayout& line) {
  MtCameraConfig c;
  c.name = face == sim::BilletFace::kA ? "CA" : "CB";
  sim::BilletGeometry g;
  g.width_m = line.billet_width_m;
  const Eigen::Isometry3d T_wb = nominalBilletPose(line, line.mt_station_y_m);
  const Eigen::Vector3d centre = T_wb * sim::facePointStraight(g, face, 0.5 * g.width_m, 0.0);
  const Eigen::Vector3d n = T_wb.linear() * sim::faceNormalStraight(face);
  const Eigen::Vector3d across =
      T_wb.linear() * (sim::facePointStraight(g, face, 1.0, 0.0) -
                       sim::facePointStraight(g, face, 0.0, 0.0));
  const Eigen::Vector3d z = -n;
  const Eigen::Vector3d x = across.normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.col(0) = x;
  R.col(1) = y;
  R.col(2) = z;
  c.T_world_camera = Eigen::Isometry3d::Identity();
  c.T_world_camera.linear() = R;
  c.T_world_camera.translation() = centre + line.mt_standoff_m * n;
  c.uv_aim_distance_m = line.mt_standoff_m;
  return c;
}

double mtMillimetresPerPixel(const MtCameraConfig& camera, double standoff_m) {
  return 1000.0 * standoff_m / camera.intrinsics.fx_px;
}

int MtImage::at(int u, int v) const {
  if (u < 0 || v < 0 || u >= width || v >= height) return 0;
  const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(width) + u;
  if (format == PixelFormat::kMono8) return i < mono8.size() ? mono8[i] : 0;
  return i < mono16.size() ? mono16[i] : 0;
}

// ---- 3D camera ---------------------------------------------------------------------------------

std::string DepthCameraConfig::validate() const {
  detail::Problems p;
  intrinsicsProblems(p, intrinsics, "intrinsics");
  p.pose(T_world_camera, "T_world_camera");
  p.require(std::isfinite(depth_scale_m) && depth_scale_m >= 1e-6 && depth_scale_m <= 0.01,
            "depth_scale_m must be in [1e-6, 0.01]");
  p.positive(min_range_m, "min_range_m");
  p.require(std::isfinite(max_range_m) && max_range_m > min_range_m,
            "max_range_m must be finite and > min_range_m");
  p.require(projector_offset_cam_m.allFinite(), "projector_offset_cam_m must be finite");
  p.require(shadow_map_width >= 16 && shadow_map_width <= kMaxSide,
            "shadow_map_width must be in [16, 16384]");
  p.require(shadow_map_height >= 16 && shadow_map_height <= kMaxSide,
            "shadow_map_height must be in [16, 16384]");
  p.nonNegative(shadow_bias_m, "shadow_bias_m");
  p.nonNegative(noise_sigma_m, "noise_sigma_m");
  p.positive(noise_reference_depth_m, "noise_reference_depth_m");
  p.nonNegative(quantization_step_m, "quantization_step_m");
  p.require(std::isfinite(grazing_angle_rad) && grazing_angle_rad > 0.0 &&
                grazing_angle_rad <= kPi / 2,
            "grazing_angle_rad must be in (0, pi/2]");
  p.fraction(dropout_fraction, "dropout_fraction");
  p.positive(flying_jump_threshold_m, "flying_jump_threshold_m");
  p.fraction(flying_probability, "flying_probability");
  p.fraction(outlier_fraction, "outlier_fraction");
  p.positive(outlier_min_depth_m, "outlier_min_depth_m");
  p.require(std::isfinite(outlier_max_depth_m) && outlier_max_depth_m >= outlier_min_depth_m,
            "outlier_max_depth_m must be finite and >= outlier_min_depth_m");
  if (dropout_enabled && outliers_enabled) {
    p.require(!(dropout_fraction + outlier_fraction > 1.0),
              "dropout_fraction + outlier_fraction must be <= 1");
  }
  p.fraction(wet_dropout_probability, "wet_dropout_probability");
  p.require(std::isfinite(wet_noise_factor) && wet_noise_factor >= 1.0,
            "wet_noise_factor must be finite and >= 1");
  p.nonNegative(intensity_gain, "intensity_gain");
  p.fraction(ambient, "ambient");
  p.nonNegative(intensity_noise_dn, "intensity_noise_dn");
  p.require(std::isfinite(mesh_step_m) && mesh_step_m >= 1e-4 && mesh_step_m <= 0.2,
            "mesh_step_m must be in [1e-4, 0.2]");
  p.require(worker_threads >= 1 && worker_threads <= 64, "worker_threads must be in [1, 64]");
  return p.str();
}

DepthCameraConfig withoutDepthEffects(DepthCameraConfig c) {
  c.noise_enabled = false;
  c.quantization_enabled = false;
  c.grazing_dropout_enabled = false;
  c.shadow_dropout_enabled = false;
  c.dropout_enabled = false;
  c.flying_pixels_enabled = false;
  c.outliers_enabled = false;
  c.wet_patches_enabled = false;
  c.intensity_noise_enabled = false;
  return c;
}

DepthCameraConfig defaultDepthCamera(const LineLayout& line) {
  DepthCameraConfig c;
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d(-1.0, 0.0, 0.0);  // x_3d = -X_W
  R.col(1) = Eigen::Vector3d(0.0, 1.0, 0.0);   // y_3d = +Y_W
  R.col(2) = Eigen::Vector3d(0.0, 0.0, -1.0);  // z_3d = -Z_W
  c.T_world_camera = Eigen::Isometry3d::Identity();
  c.T_world_camera.linear() = R;
  c.T_world_camera.translation() =
      Eigen::Vector3d(0.0, line.depth_station_y_m, line.ridgeZ() + line.depth_height_m);
  c.noise_reference_depth_m = line.depth_height_m;
  return c;
}

double DepthCapture::depthAt(int u, int v) const {
  const int w = intrinsics.width;
  if (u < 0 || v < 0 || u >= w || v >= intrinsics.height) return std::numeric_limits<double>::quiet_NaN();
  const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(w) + u;
  if (i >= depth_z16.size() || depth_z16[i] == 0) return std::numeric_limits<double>::quiet_NaN();
  return depth_z16[i] * depth_scale_m;
}

sim::DepthFrame DepthCapture::toDepthFrame() const {
  sim::DepthFrame f;
  f.intrinsics = intrinsics;
  f.depth_m.resize(depth_z16.size());
  for (std::size_t i = 0; i < depth_z16.size(); ++i) {
    f.depth_m[i] = depth_z16[i] == 0 ? std::numeric_limits<float>::quiet_NaN()
                                     : static_cast<float>(depth_z16[i] * depth_scale_m);
  }
  return f;
}

bool DepthCapture::pointAt(int u, int v, Eigen::Vector3d& p_cam) const {
  const double z = depthAt(u, v);
  if (std::isnan(z)) return false;
  p_cam = sim::pointFromDepth(intrinsics, u, v, z);
  return true;
}

}  // namespace billetmark::render
