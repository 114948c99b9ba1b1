// The 3D camera: depth against an exact ray cast, the error model's effects one by one,
// the projector shadow, the intensity image, determinism.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "render/renderer.hpp"
#include "render_test_support.hpp"
#include "sim/analytic_cloud.hpp"

namespace billetmark::render {
namespace {

constexpr double kPi = 3.14159265358979323846;
double deg(double d) { return d * kPi / 180.0; }

double median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

Renderer& renderer() {
  static Renderer r;
  return r;
}

/// The analytic cloud's scene rebuilt as a SceneState: a sharp-cornered billet much longer than
/// the view, no rollers, the floor 1.5 m below the camera; the camera of defaultDepthCamera with
/// the analytic test's odd 801 x 601 intrinsics; the pose offset applied about the centre axis.
struct ComparableScene {
  SceneState scene;
  DepthCameraConfig camera;
  sim::AnalyticSceneConfig analytic;
};

ComparableScene comparable(const sim::BilletPoseOffset& pose) {
  const LineLayout line;
  ComparableScene c;
  c.camera = withoutDepthEffects(defaultDepthCamera(line));
  c.camera.intrinsics = sim::centredIntrinsics(801, 601, 1400.0, 1400.0);
  c.camera.keep_truth = true;
  const double cam_z = c.camera.T_world_camera.translation().z();
  c.scene.floor.z_m = cam_z - 1.5;
  BilletInstance b;
  b.geometry.corner_radius_m = 0.0;
  b.geometry.length_m = 14.0;
  const double y = line.depth_station_y_m;
  const Eigen::Isometry3d nominal = nominalBilletPose(line, y + 7.0);
  const double h = b.geometry.width_m / std::sqrt(2.0);
  const Eigen::Vector3d c_w(0.0, y, line.ridgeZ() - h);
  Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
  offset.translate(Eigen::Vector3d(pose.lateral_m, 0.0, pose.height_m));
  offset.translate(c_w);
  offset.rotate(Eigen::AngleAxisd(pose.yaw_rad, Eigen::Vector3d::UnitZ()));
  offset.rotate(Eigen::AngleAxisd(pose.roll_rad, Eigen::Vector3d::UnitY()));
  offset.translate(-c_w);
  b.T_world_billet = offset * nominal;
  c.scene.billets.push_back(b);
  c.analytic = sim::withoutSensorEffects(sim::AnalyticSceneConfig{});
  c.analytic.camera = c.camera.intrinsics;
  c.analytic.rollers.clear();
  c.analytic.ridge_depth_m = line.depth_height_m;
  c.analytic.floor_depth_m = 1.5;
  return c;
}

class DepthVsRayCast : public ::testing::TestWithParam<sim::BilletPoseOffset> {};

TEST_P(DepthVsRayCast, FacesMatchTheExactRayCast) {
  const sim::BilletPoseOffset pose = GetParam();
  const ComparableScene c = comparable(pose);
  const DepthCapture cap = renderer().render(c.scene, c.camera, 3);
  ASSERT_EQ(cap.error, "");
  const sim::AnalyticCloud truth = sim::renderAnalyticCloud(c.analytic, pose, 3);
  ASSERT_EQ(truth.error, "");
  const int W = c.camera.intrinsics.width;
  const int H = c.camera.intrinsics.height;
  std::vector<double> err_z16;
  std::vector<double> err_linear;
  int label_same = 0;
  int label_total = 0;
  for (int v = 2; v < H - 2; ++v) {
    for (int u = 2; u < W - 2; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * W + u;
      const sim::SurfaceLabel l = truth.surface[i];
      if (l != sim::SurfaceLabel::kFaceA && l != sim::SurfaceLabel::kFaceB) continue;
      bool interior = true;
      for (int dv = -2; dv <= 2 && interior; ++dv) {
        for (int du = -2; du <= 2; ++du) {
          if (truth.surface[i + static_cast<std::ptrdiff_t>(dv) * W + du] != l) interior = false;
        }
      }
      if (!interior) continue;
      ++label_total;
      const DepthSurface mine = cap.surface[i];
      if ((l == sim::SurfaceLabel::kFaceA && mine == DepthSurface::kFaceA) ||
          (l == sim::SurfaceLabel::kFaceB && mine == DepthSurface::kFaceB)) {
        ++label_same;
      }
      const double z = cap.depthAt(u, v);
      ASSERT_FALSE(std::isnan(z)) << u << " " << v;
      err_z16.push_back(std::abs(z - truth.ideal_depth_m[i]));
      err_linear.push_back(std::abs(cap.ideal_depth_m[i] - truth.ideal_depth_m[i]));
    }
  }
  ASSERT_GT(label_total, 50000);
  std::printf("  face pixels %d, labels agree %.4f, |z16 - exact| median %.4f mm max %.4f mm, "
              "|linearized depth buffer - exact| median %.5f mm max %.5f mm\n",
              label_total, static_cast<double>(label_same) / label_total, 1e3 * median(err_z16),
              1e3 * *std::max_element(err_z16.begin(), err_z16.end()), 1e3 * median(err_linear),
              1e3 * *std::max_element(err_linear.begin(), err_linear.end()));
  EXPECT_GT(label_same, 0.995 * label_total);
  // Z16 at 0.1 mm: rounding alone is up to 0.05 mm.
  EXPECT_LT(median(err_z16), 0.05e-3);
  EXPECT_LT(*std::max_element(err_z16.begin(), err_z16.end()), 0.1e-3);
  // The linearized depth buffer itself, before Z16.
  EXPECT_LT(median(err_linear), 2e-6);
  EXPECT_LT(*std::max_element(err_linear.begin(), err_linear.end()), 2e-5);
}

std::string poseName(const ::testing::TestParamInfo<sim::BilletPoseOffset>& param) {
  static const char* const kNames[] = {"nominal", "roll3_yaw2_lat10_up5", "rollm6_yawm1_latm20_downm10"};
  return kNames[param.index];
}

INSTANTIATE_TEST_SUITE_P(Poses, DepthVsRayCast,
                         ::testing::Values(sim::BilletPoseOffset{},
                                           sim::BilletPoseOffset{deg(3.0), deg(2.0), 0.010, 0.005},
                                           sim::BilletPoseOffset{deg(-6.0), deg(-1.0), -0.02, -0.01}),
                         poseName);

// ---- the error model ----------------------------------------------------------------------------

/// The sample line scene with more wet patches, the 3D camera at reduced size with every effect on.
struct EffectsScene {
  SceneState scene;
  DepthCameraConfig camera;
};

EffectsScene effectsScene() {
  EffectsScene e;
  e.scene = testing::lineScene();
  e.scene.billets[0].wet.density_per_m2 = 60.0;
  e.camera = defaultDepthCamera(testing::sampleLine());
  e.camera.intrinsics = sim::resampledIntrinsics(e.camera.intrinsics, 960, 600);
  e.camera.keep_truth = true;
  e.camera.outlier_fraction = 0.01;
  return e;
}

int countBits(const DepthCapture& c, std::uint8_t bit) {
  int n = 0;
  for (const std::uint8_t e : c.effects) n += (e & bit) ? 1 : 0;
  return n;
}

struct EffectSwitch {
  const char* name;
  bool DepthCameraConfig::*flag;
  std::uint8_t bits;
};

TEST(DepthEffects, EachSwitchChangesOnlyItsOwnPixels) {
  const EffectsScene e = effectsScene();
  const DepthCapture base = renderer().render(e.scene, e.camera, 21);
  ASSERT_EQ(base.error, "");
  const EffectSwitch switches[] = {
      {"dropout", &DepthCameraConfig::dropout_enabled, kDepthDropout},
      {"flying", &DepthCameraConfig::flying_pixels_enabled, kDepthFlying},
      {"grazing", &DepthCameraConfig::grazing_dropout_enabled, kDepthGrazingDropout},
      {"shadow", &DepthCameraConfig::shadow_dropout_enabled, kDepthShadowDropout},
      {"outliers", &DepthCameraConfig::outliers_enabled, kDepthOutlier},
      {"wet", &DepthCameraConfig::wet_patches_enabled, static_cast<std::uint8_t>(kDepthWet | kDepthWetDropout)},
  };
  for (const EffectSwitch& s : switches) {
    SCOPED_TRACE(s.name);
    const int affected = countBits(base, s.bits);
    EXPECT_GT(affected, 20) << "the scene should show this effect";
    DepthCameraConfig off = e.camera;
    off.*(s.flag) = false;
    const DepthCapture other = renderer().render(e.scene, off, 21);
    ASSERT_EQ(other.error, "");
    EXPECT_EQ(countBits(other, s.bits), 0);
    int changed_elsewhere = 0;
    int changed_here = 0;
    for (std::size_t i = 0; i < base.depth_z16.size(); ++i) {
      const bool mine = (base.effects[i] & s.bits) != 0;
      if (base.depth_z16[i] != other.depth_z16[i]) {
        (mine ? changed_here : changed_elsewhere) += 1;
        if (!mine && changed_elsewhere <= 5) {
          std::printf("  %s: pixel %zu,%zu effects %d -> %d, z16 %d -> %d, surface %d, ideal %.5f -> %.5f\n", s.name,
                      i % base.intrinsics.width, i / base.intrinsics.width, base.effects[i], other.effects[i],
                      base.depth_z16[i], other.depth_z16[i], static_cast<int>(base.surface[i]),
                      base.ideal_depth_m[i], other.ideal_depth_m[i]);
        }
      }
    }
    EXPECT_EQ(changed_elsewhere, 0);
    EXPECT_GT(changed_here, affected / 2);
  }
}

TEST(DepthEffects, NoiseGrowsWithDepthSquaredAtTheConfiguredSigma) {
  EffectsScene e = effectsScene();
  DepthCameraConfig c = withoutDepthEffects(e.camera);
  c.noise_enabled = true;
  c.noise_sigma_m = 3e-4;  // well above the Z16 step
  const DepthCapture cap = renderer().render(e.scene, c, 5);
  ASSERT_EQ(cap.error, "");
  double sum2_face = 0.0;
  int n_face = 0;
  double sum2_floor = 0.0;
  int n_floor = 0;
  for (std::size_t i = 0; i < cap.depth_z16.size(); ++i) {
    if (cap.depth_z16[i] == 0) continue;
    const double z0 = cap.ideal_depth_m[i];
    const double sigma = c.noise_sigma_m * (z0 / c.noise_reference_depth_m) * (z0 / c.noise_reference_depth_m);
    const double r = (cap.depth_z16[i] * cap.depth_scale_m - z0) / sigma;
    if (cap.surface[i] == DepthSurface::kFaceA || cap.surface[i] == DepthSurface::kFaceB) {
      sum2_face += r * r;
      ++n_face;
    } else if (cap.surface[i] == DepthSurface::kFloor) {
      sum2_floor += r * r;
      ++n_floor;
    }
  }
  ASSERT_GT(n_face, 10000);
  ASSERT_GT(n_floor, 10000);
  // Normalized by sigma(z): unit spread on the faces (0.55-0.65 m) and on the floor (1.5 m),
  // so the noise follows z^2.
  EXPECT_NEAR(std::sqrt(sum2_face / n_face), 1.0, 0.08);
  EXPECT_NEAR(std::sqrt(sum2_floor / n_floor), 1.0, 0.08);
}

TEST(DepthEffects, QuantizationStepsGrowWithDepth) {
  EffectsScene e = effectsScene();
  DepthCameraConfig c = withoutDepthEffects(e.camera);
  c.quantization_enabled = true;
  c.quantization_step_m = 1e-3;  // 1 mm at 0.55 m, 7.4 mm at 1.5 m
  const DepthCapture cap = renderer().render(e.scene, c, 5);
  ASSERT_EQ(cap.error, "");
  const double qk = c.quantization_step_m / (c.noise_reference_depth_m * c.noise_reference_depth_m);
  int checked = 0;
  for (std::size_t i = 0; i < cap.depth_z16.size(); i += 7) {
    if (cap.depth_z16[i] == 0) continue;
    const double z0 = cap.ideal_depth_m[i];
    const double z = cap.depth_z16[i] * cap.depth_scale_m;
    const double step = c.quantization_step_m * (z0 / c.noise_reference_depth_m) * (z0 / c.noise_reference_depth_m);
    ASSERT_LE(std::abs(z - z0), 0.5 * step * 1.05 + cap.depth_scale_m);
    // On a level z = 1 / (qk n), up to the Z16 rounding (0.05 mm = 0.05 of a 1 mm step or less).
    const double n = 1.0 / (qk * z);
    ASSERT_LT(std::abs(n - std::round(n)), 0.06) << z;
    ++checked;
  }
  EXPECT_GT(checked, 10000);
}

TEST(DepthEffects, ProjectorShadowFallsAwayFromTheProjector) {
  const EffectsScene e = effectsScene();
  const DepthCapture cap = renderer().render(e.scene, e.camera, 1);
  ASSERT_EQ(cap.error, "");
  // The projector is offset to +x_3d: the billet's shadow lies on the floor at -x_3d.
  int shadow_minus = 0;
  int shadow_plus = 0;
  const int W = cap.intrinsics.width;
  for (std::size_t i = 0; i < cap.effects.size(); ++i) {
    if (!(cap.effects[i] & kDepthShadowDropout) || cap.surface[i] != DepthSurface::kFloor) continue;
    const int u = static_cast<int>(i % W);
    (u < cap.intrinsics.cx_px ? shadow_minus : shadow_plus) += 1;
  }
  EXPECT_GT(shadow_minus, 2000);
  EXPECT_LT(shadow_plus, shadow_minus / 20);
  // No shadow on the billet's upper faces (the projector sees both).
  int face_shadow = 0;
  for (std::size_t i = 0; i < cap.effects.size(); ++i) {
    if ((cap.surface[i] == DepthSurface::kFaceA || cap.surface[i] == DepthSurface::kFaceB) &&
        (cap.effects[i] & kDepthShadowDropout)) {
      ++face_shadow;
    }
  }
  EXPECT_EQ(face_shadow, 0);
}

// ---- intensity --------------------------------------------------------------------------------

double meanAlong(const DepthCapture& c, const std::vector<Eigen::Vector2d>& pl, double offset_u) {
  double sum = 0.0;
  int n = 0;
  for (const Eigen::Vector2d& p : pl) {
    const int u = static_cast<int>(std::lround(p.x() + offset_u));
    const int v = static_cast<int>(std::lround(p.y()));
    if (u < 0 || v < 0 || u >= c.intrinsics.width || v >= c.intrinsics.height) continue;
    sum += c.intensity[static_cast<std::size_t>(v) * c.intrinsics.width + u];
    ++n;
  }
  return n > 0 ? sum / n : std::nan("");
}

TEST(DepthIntensity, ChalkIsBrightAndTheCrackFaintlyDark) {
  EffectsScene e = effectsScene();
  e.scene.billets[0].wet.density_per_m2 = 0.0;
  DepthCameraConfig c = e.camera;
  c.intensity_noise_enabled = false;
  c.intrinsics = defaultDepthCamera().intrinsics;  // full resolution: the crack is sub-pixel
  const DepthCapture cap = renderer().render(e.scene, c, 1);
  ASSERT_EQ(cap.error, "");
  const FlawTruthPx* f4 = nullptr;
  for (const FlawTruthPx& f : cap.flaws) {
    if (f.flaw_id == 5) f4 = &f;  // flaw 5 carries no chalk
  }
  ASSERT_NE(f4, nullptr);
  // The crack is narrower than a pixel and its centre line falls anywhere within one: the
  // darkest of the columns within a pixel of it (the texture's grain moves a column's mean by
  // about 1%).
  double on = meanAlong(cap, f4->centre_px, 0.0);
  for (double o : {-1.0, 1.0}) on = std::min(on, meanAlong(cap, f4->centre_px, o));
  const double beside = 0.5 * (meanAlong(cap, f4->centre_px, -6.0) + meanAlong(cap, f4->centre_px, 6.0));
  EXPECT_LT(on, 0.97 * beside);  // visible ...
  EXPECT_GT(on, 0.6 * beside);   // ... but faint
  // Chalk (beside flaw 4, 1.5 mm off its line) is much brighter than the steel 10 mm away.
  const FlawTruthPx* chalked = nullptr;
  for (const FlawTruthPx& f : cap.flaws) {
    if (f.flaw_id == 4) chalked = &f;
  }
  ASSERT_NE(chalked, nullptr);
  const double chalk = meanAlong(cap, chalked->centre_px, 0.0);
  const double steel = meanAlong(cap, chalked->centre_px, 26.0);
  EXPECT_GT(chalk, steel + 40.0);
}

TEST(DepthIntensity, SurfaceTextureIsFixedOnTheBillet) {
  // Moving the billet by 20 mm along travel moves its texture with it: the intensity at a fixed
  // spot of the billet is the same (the light barely changes over 20 mm).
  EffectsScene e = effectsScene();
  DepthCameraConfig c = withoutDepthEffects(e.camera);
  const DepthCapture a = renderer().render(e.scene, c, 1);
  SceneState moved = e.scene;
  moved.billets[0].T_world_billet.translation().y() += 0.02;
  const DepthCapture b = renderer().render(moved, c, 1);
  ASSERT_EQ(a.error, "");
  ASSERT_EQ(b.error, "");
  const int W = c.intrinsics.width;
  const double px = 0.02 * c.intrinsics.fy_px / 0.6;  // rows the face moves (about 0.6 m deep)
  double diff = 0.0;
  double spread = 0.0;
  int n = 0;
  for (int v = 100; v < 450; ++v) {
    for (int u = 420; u < 470; ++u) {  // face A
      const std::size_t i = static_cast<std::size_t>(v) * W + u;
      const std::size_t j = static_cast<std::size_t>(v + static_cast<int>(std::lround(px))) * W + u;
      if (a.surface[i] != DepthSurface::kFaceA || b.surface[j] != DepthSurface::kFaceA) continue;
      diff += std::abs(static_cast<double>(a.intensity[i]) - b.intensity[j]);
      spread += std::abs(static_cast<double>(a.intensity[i]) - a.intensity[i + 3]);
      ++n;
    }
  }
  ASSERT_GT(n, 5000);
  EXPECT_LT(diff / n, 0.5 * spread / n);
}

// ---- determinism ------------------------------------------------------------------------------

TEST(DepthDeterminism, SameSeedSameBitsAnyThreadCount) {
  const EffectsScene e = effectsScene();
  const DepthCapture a = renderer().render(e.scene, e.camera, 77);
  DepthCameraConfig one = e.camera;
  one.worker_threads = 1;
  Renderer fresh;
  const DepthCapture b = fresh.render(e.scene, one, 77);
  ASSERT_EQ(a.error, "");
  ASSERT_EQ(b.error, "");
  EXPECT_EQ(a.depth_z16, b.depth_z16);
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.effects, b.effects);
  ASSERT_EQ(a.flaws.size(), b.flaws.size());
  for (std::size_t k = 0; k < a.flaws.size(); ++k) EXPECT_EQ(a.flaws[k].centre_px, b.flaws[k].centre_px);
  const DepthCapture c = renderer().render(e.scene, e.camera, 78);
  EXPECT_NE(a.depth_z16, c.depth_z16);
  EXPECT_NE(a.intensity, c.intensity);
}

TEST(DepthTruth, FlawPolylinesLieOnTheFlawsCrack) {
  const EffectsScene e = effectsScene();
  const DepthCapture cap = renderer().render(e.scene, e.camera, 1);
  ASSERT_EQ(cap.error, "");
  ASSERT_EQ(cap.flaws.size(), 2u);  // flaws 4 and 5 are at the 3D station
  for (const FlawTruthPx& f : cap.flaws) {
    ASSERT_FALSE(f.centre_px.empty());
    // Each truth pixel back-projects (with the measured depth) to the flaw's line on the billet.
    const BilletInstance& b = e.scene.billets[0];
    const sim::FlawLine* line = nullptr;
    for (const sim::FlawLine& fl : b.flaws) {
      if (fl.id == f.flaw_id) line = &fl;
    }
    ASSERT_NE(line, nullptr);
    int checked = 0;
    for (std::size_t k = 0; k < f.centre_px.size(); k += 20) {
      const int u = static_cast<int>(std::lround(f.centre_px[k].x()));
      const int v = static_cast<int>(std::lround(f.centre_px[k].y()));
      const std::size_t i = static_cast<std::size_t>(v) * cap.intrinsics.width + u;
      if (std::isnan(cap.ideal_depth_m[i])) continue;
      const Eigen::Vector3d pc = sim::pointFromDepth(cap.intrinsics, f.centre_px[k].x(), f.centre_px[k].y(), cap.ideal_depth_m[i]);
      const Eigen::Vector3d pb = b.T_world_billet.inverse() * (cap.T_world_camera * pc);
      const Eigen::Vector3d on_line = sim::facePointStraight(b.geometry, line->face, line->across_m, -pb.y());
      EXPECT_LT((pb - on_line).norm(), 1.5e-3);  // the depth is read at the rounded pixel
      ++checked;
    }
    EXPECT_GT(checked, 5);
  }
}

}  // namespace
}  // namespace billetmark::render
