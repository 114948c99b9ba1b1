#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "sim/analytic_cloud.hpp"

namespace billetmark::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
const double kSqrt2 = std::sqrt(2.0);

double deg(double x) { return x * kPi / 180.0; }

/// 801 x 601 with fx = 1400: odd, so pixel (400, 300) looks exactly down the optical axis and
/// row 300 is the plane y_3d = 0.
CameraIntrinsics oddCamera() { return centredIntrinsics(801, 601, 1400.0, 1400.0); }

AnalyticSceneConfig idealOddConfig() {
  AnalyticSceneConfig c = withoutSensorEffects(AnalyticSceneConfig{});
  c.camera = oddCamera();
  return c;
}

AnalyticCloud renderOk(const AnalyticSceneConfig& c, const BilletPoseOffset& pose = {},
                       std::uint64_t seed = 1) {
  AnalyticCloud cloud = renderAnalyticCloud(c, pose, seed);
  EXPECT_TRUE(cloud.error.empty()) << cloud.error;
  return cloud;
}

std::size_t idx(const CameraIntrinsics& k, int u, int v) {
  return static_cast<std::size_t>(v) * static_cast<std::size_t>(k.width) + u;
}

bool sameBits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

double angleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

/// Planes of the scene, derived here from the scene description (not from the renderer):
/// n.p + o = 0 with n unit.
struct Plane {
  Eigen::Vector3d n;
  double o;
  double distance(const Eigen::Vector3d& p) const { return std::abs(n.dot(p) + o); }
};

std::vector<Plane> rollerPlanes(const AnalyticSceneConfig& c) {
  const double h = c.billet_width_m / kSqrt2;
  const double d = c.ridge_depth_m;
  std::vector<Plane> planes;
  // Groove walls z = d + 2h - |x|, flange top z = d + h - flange_height_m.
  planes.push_back({Eigen::Vector3d(1, 0, -1) / kSqrt2, (d + 2 * h) / kSqrt2});
  planes.push_back({Eigen::Vector3d(-1, 0, -1) / kSqrt2, (d + 2 * h) / kSqrt2});
  planes.push_back({Eigen::Vector3d(0, 0, 1), -(d + h - c.flange_height_m)});
  planes.push_back({Eigen::Vector3d(1, 0, 0), -c.roller_half_width_m});
  planes.push_back({Eigen::Vector3d(1, 0, 0), c.roller_half_width_m});
  for (const RollerPlacement& r : c.rollers) {
    planes.push_back({Eigen::Vector3d(0, 1, 0), -(r.centre_y_m - 0.5 * r.length_m)});
    planes.push_back({Eigen::Vector3d(0, 1, 0), -(r.centre_y_m + 0.5 * r.length_m)});
  }
  return planes;
}

Plane facePlane(const FaceTruth& f) { return {f.normal, f.offset_m}; }

// ---- configuration and helpers ---------------------------------------------------------------

TEST(AnalyticCloudConfig, DefaultsAreValid) {
  AnalyticSceneConfig c;
  EXPECT_EQ(c.validate(), "");
  EXPECT_EQ(c.camera.width, 1920);
  EXPECT_EQ(c.camera.height, 1200);
  EXPECT_DOUBLE_EQ(c.camera.cx_px, (1920 - 1) / 2.0);
  EXPECT_DOUBLE_EQ(c.camera.cy_px, (1200 - 1) / 2.0);
  EXPECT_NEAR(c.grazing_angle_rad, deg(80.0), 1e-15);
  EXPECT_EQ(validatePose(BilletPoseOffset{}), "");
}

TEST(AnalyticCloudConfig, ValidateNamesTheBadField) {
  struct Case {
    const char* field;
    void (*spoil)(AnalyticSceneConfig&);
  };
  const Case cases[] = {
      {"camera.width", [](AnalyticSceneConfig& c) { c.camera.width = -5; }},
      {"camera.height", [](AnalyticSceneConfig& c) { c.camera.height = 0; }},
      {"camera.fx_px", [](AnalyticSceneConfig& c) { c.camera.fx_px = 0.0; }},
      {"camera.fy_px", [](AnalyticSceneConfig& c) { c.camera.fy_px = -1.0; }},
      {"camera.cx_px", [](AnalyticSceneConfig& c) { c.camera.cx_px = std::nan(""); }},
      {"billet_width_m", [](AnalyticSceneConfig& c) { c.billet_width_m = 0.0; }},
      {"ridge_depth_m", [](AnalyticSceneConfig& c) { c.ridge_depth_m = -0.5; }},
      {"dropout_fraction", [](AnalyticSceneConfig& c) { c.dropout_fraction = 1.5; }},
      {"outlier_fraction", [](AnalyticSceneConfig& c) { c.outlier_fraction = -0.1; }},
      {"flying_probability", [](AnalyticSceneConfig& c) { c.flying_probability = 2.0; }},
      {"noise_sigma_m", [](AnalyticSceneConfig& c) { c.noise_sigma_m = -1e-4; }},
      {"quantization_step_m", [](AnalyticSceneConfig& c) { c.quantization_step_m = -1.0; }},
      {"grazing_angle_rad", [](AnalyticSceneConfig& c) { c.grazing_angle_rad = 2.0; }},
      {"max_range_m", [](AnalyticSceneConfig& c) { c.max_range_m = 0.1; }},
      {"rollers[0].length_m", [](AnalyticSceneConfig& c) { c.rollers[0].length_m = 0.0; }},
      {"floor_depth_m", [](AnalyticSceneConfig& c) { c.floor_depth_m = 0.6; }},
      {"outlier_max_depth_m", [](AnalyticSceneConfig& c) { c.outlier_max_depth_m = 0.1; }},
      {"dropout_fraction + outlier_fraction",
       [](AnalyticSceneConfig& c) {
         c.dropout_fraction = 0.7;
         c.outlier_fraction = 0.4;
       }},
  };
  for (const Case& kase : cases) {
    AnalyticSceneConfig c;
    kase.spoil(c);
    const std::string problems = c.validate();
    EXPECT_NE(problems.find(kase.field), std::string::npos)
        << "field " << kase.field << ", got: '" << problems << "'";
    // Rendering refuses the same config, saying why, with an empty frame.
    c.camera = oddCamera();
    kase.spoil(c);
    const AnalyticCloud cloud = renderAnalyticCloud(c, {}, 1);
    EXPECT_NE(cloud.error.find(kase.field), std::string::npos) << kase.field;
    EXPECT_TRUE(cloud.frame.depth_m.empty()) << kase.field;
  }
}

TEST(AnalyticCloudConfig, ValidatePoseNamesTheBadField) {
  BilletPoseOffset p;
  p.roll_rad = deg(50.0);
  EXPECT_NE(validatePose(p).find("roll_rad"), std::string::npos);
  p = {};
  p.yaw_rad = kPi / 2;
  EXPECT_NE(validatePose(p).find("yaw_rad"), std::string::npos);
  p = {};
  p.lateral_m = std::numeric_limits<double>::infinity();
  EXPECT_NE(validatePose(p).find("lateral_m"), std::string::npos);
  p = {};
  p.height_m = std::nan("");
  EXPECT_NE(validatePose(p).find("height_m"), std::string::npos);
  const AnalyticCloud cloud = renderAnalyticCloud(idealOddConfig(), p, 1);
  EXPECT_NE(cloud.error.find("pose.height_m"), std::string::npos) << cloud.error;
}

TEST(AnalyticCloudIntrinsics, CropKeepsPitchResampleKeepsFieldOfView) {
  const CameraIntrinsics full;
  const CameraIntrinsics crop = croppedIntrinsics(full, 800, 400);
  EXPECT_EQ(crop.width, 800);
  EXPECT_EQ(crop.height, 400);
  EXPECT_DOUBLE_EQ(crop.fx_px, 1400.0);
  EXPECT_DOUBLE_EQ(crop.cx_px, 399.5);
  EXPECT_DOUBLE_EQ(crop.cy_px, 199.5);
  // Pixel pitch at the ridge: ~0.39 mm.
  const double pitch = (pointFromDepth(crop, 1, 0, 0.55) - pointFromDepth(crop, 0, 0, 0.55)).norm();
  EXPECT_NEAR(pitch, 0.55 / 1400.0, 1e-15);
  EXPECT_NEAR(pitch, 0.39e-3, 0.01e-3);

  const CameraIntrinsics half = resampledIntrinsics(full, 960, 600);
  EXPECT_DOUBLE_EQ(half.fx_px, 700.0);
  EXPECT_DOUBLE_EQ(half.fy_px, 700.0);
  EXPECT_DOUBLE_EQ(half.cx_px, 479.5);
  EXPECT_DOUBLE_EQ(half.cy_px, 299.5);
  // The frame's corner pixel edges look along the same rays.
  EXPECT_NEAR((-0.5 - half.cx_px) / half.fx_px, (-0.5 - full.cx_px) / full.fx_px, 1e-15);

  const CameraIntrinsics c = centredIntrinsics(801, 601, 1000.0, 1100.0);
  EXPECT_DOUBLE_EQ(c.cx_px, 400.0);
  EXPECT_DOUBLE_EQ(c.cy_px, 300.0);
  EXPECT_DOUBLE_EQ(c.fy_px, 1100.0);
}

TEST(AnalyticCloudIntrinsics, PointFromDepthInvertsProjection) {
  const CameraIntrinsics k{640, 480, 500.0, 520.0, 320.3, 241.7};
  const Eigen::Vector3d p(-0.12, 0.07, 0.61);
  const double u = k.fx_px * p.x() / p.z() + k.cx_px;
  const double v = k.fy_px * p.y() / p.z() + k.cy_px;
  EXPECT_LT((pointFromDepth(k, u, v, p.z()) - p).norm(), 1e-15);
  EXPECT_LT((pointFromDepth(k, k.cx_px, k.cy_px, 0.55) - Eigen::Vector3d(0, 0, 0.55)).norm(),
            1e-15);
}

// ---- nominal geometry ------------------------------------------------------------------------

TEST(AnalyticCloudGeometry, NominalCentrePixelSeesTheRidge) {
  const AnalyticSceneConfig c = idealOddConfig();
  const AnalyticCloud cloud = renderOk(c);
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  // Column cx at rows with y < 0 (no roller there): always the ridge, at ridge depth.
  for (int v = 0; v <= 300; ++v) {
    const std::size_t i = idx(k, 400, v);
    ASSERT_NEAR(cloud.ideal_depth_m[i], c.ridge_depth_m, 1e-12) << "row " << v;
    ASSERT_EQ(cloud.frame.depth_m[i], static_cast<float>(cloud.ideal_depth_m[i]));
  }
  EXPECT_NEAR((cloud.ridge_at_y0 - Eigen::Vector3d(0, 0, 0.55)).norm(), 0.0, 1e-15);
  EXPECT_NEAR((cloud.centre_at_y0 - Eigen::Vector3d(0, 0, 0.55 + 0.14 / kSqrt2)).norm(), 0.0,
              1e-15);
  EXPECT_NEAR((cloud.ridge_direction - Eigen::Vector3d::UnitY()).norm(), 0.0, 1e-15);
}

TEST(AnalyticCloudGeometry, FullFrameCentreColumnsStraddleTheRidge) {
  // Even width: the two centre columns look 0.5 px either side of the axis, onto A and B.
  AnalyticSceneConfig c = withoutSensorEffects(AnalyticSceneConfig{});
  const AnalyticCloud cloud = renderOk(c);
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  const double a = 0.5 / k.fx_px;
  const double expected = c.ridge_depth_m / (1.0 - a);  // face z = d + |x|, ray |x| = a z
  for (int v = 0; v < 500; v += 7) {
    EXPECT_NEAR(cloud.ideal_depth_m[idx(k, 959, v)], expected, 1e-12);
    EXPECT_NEAR(cloud.ideal_depth_m[idx(k, 960, v)], expected, 1e-12);
    EXPECT_EQ(cloud.surface[idx(k, 959, v)], SurfaceLabel::kFaceA);
    EXPECT_EQ(cloud.surface[idx(k, 960, v)], SurfaceLabel::kFaceB);
  }
  // All four kinds of surface show in the default scene.
  std::size_t count[7] = {};
  for (SurfaceLabel s : cloud.surface) {
    ++count[static_cast<int>(s)];
  }
  EXPECT_GT(count[static_cast<int>(SurfaceLabel::kFaceA)], 100000u);
  EXPECT_GT(count[static_cast<int>(SurfaceLabel::kFaceB)], 100000u);
  EXPECT_GT(count[static_cast<int>(SurfaceLabel::kRoller)], 100000u);
  EXPECT_GT(count[static_cast<int>(SurfaceLabel::kFloor)], 100000u);
  EXPECT_EQ(count[static_cast<int>(SurfaceLabel::kBilletLower)], 0u);
  EXPECT_EQ(count[static_cast<int>(SurfaceLabel::kNone)], 0u);
}

TEST(AnalyticCloudGeometry, NominalFaceNormals) {
  const AnalyticCloud cloud = renderOk(idealOddConfig());
  EXPECT_LT((cloud.face_a.normal - Eigen::Vector3d(-1, 0, -1) / kSqrt2).norm(), 1e-15);
  EXPECT_LT((cloud.face_b.normal - Eigen::Vector3d(1, 0, -1) / kSqrt2).norm(), 1e-15);
  EXPECT_NEAR(angleBetween(cloud.face_a.normal, cloud.face_b.normal), kPi / 2, 1e-15);
  EXPECT_LT(cloud.face_a.normal.z(), 0.0);
  EXPECT_LT(cloud.face_b.normal.z(), 0.0);
  // Both planes contain the ridge.
  EXPECT_NEAR(facePlane(cloud.face_a).distance(Eigen::Vector3d(0, 0.3, 0.55)), 0.0, 1e-15);
  EXPECT_NEAR(facePlane(cloud.face_b).distance(Eigen::Vector3d(0, -0.3, 0.55)), 0.0, 1e-15);
}

TEST(AnalyticCloudGeometry, NominalTruthEdges) {
  const AnalyticSceneConfig c = idealOddConfig();
  const AnalyticCloud cloud = renderOk(c);
  const double h = 0.14 / kSqrt2;
  const double d = 0.55;
  EXPECT_LT((cloud.face_a.xmin_at_y0 - Eigen::Vector3d(-h, 0, d + h)).norm(), 1e-15);
  EXPECT_LT((cloud.face_a.xmax_at_y0 - Eigen::Vector3d(0, 0, d)).norm(), 1e-15);
  EXPECT_LT((cloud.face_b.xmin_at_y0 - Eigen::Vector3d(0, 0, d)).norm(), 1e-15);
  EXPECT_LT((cloud.face_b.xmax_at_y0 - Eigen::Vector3d(h, 0, d + h)).norm(), 1e-15);
  EXPECT_NEAR((cloud.face_a.xmax_at_y0 - cloud.face_a.xmin_at_y0).norm(), 0.14, 1e-15);
  EXPECT_NEAR((cloud.face_b.xmax_at_y0 - cloud.face_b.xmin_at_y0).norm(), 0.14, 1e-15);
}

/// Checks every noise-free pixel against the scene's planes; returns how many were checked.
std::size_t expectPixelsOnSurfaces(const AnalyticSceneConfig& c, const AnalyticCloud& cloud) {
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  const std::vector<Plane> roller = rollerPlanes(c);
  const Plane a = facePlane(cloud.face_a);
  const Plane b = facePlane(cloud.face_b);
  const Plane floor{Eigen::Vector3d(0, 0, 1), -c.floor_depth_m};
  const double L = c.billet_width_m;
  const double tol = 1e-9;
  std::size_t checked = 0;
  std::size_t failures = 0;
  for (int v = 0; v < k.height; ++v) {
    for (int u = 0; u < k.width; ++u) {
      const std::size_t i = idx(k, u, v);
      const double z = cloud.ideal_depth_m[i];
      if (std::isnan(z)) {
        continue;
      }
      ++checked;
      const Eigen::Vector3d p = pointFromDepth(k, u, v, z);
      // The float frame holds the same depth, rounded.
      bool ok = cloud.frame.depth_m[i] == static_cast<float>(z);
      double dmin = std::min({a.distance(p), b.distance(p), floor.distance(p)});
      for (const Plane& r : roller) {
        dmin = std::min(dmin, r.distance(p));
      }
      ok = ok && dmin < tol;
      const SurfaceLabel s = cloud.surface[i];
      if (s == SurfaceLabel::kFaceA || s == SurfaceLabel::kFaceB) {
        // On its plane and inside the billet's square (between the opposite faces).
        const Plane& own = s == SurfaceLabel::kFaceA ? a : b;
        ok = ok && own.distance(p) < tol;
        for (const FaceTruth* f : {&cloud.face_a, &cloud.face_b}) {
          const double sd = f->normal.dot(p) + f->offset_m;
          ok = ok && sd < tol && sd > -L - tol;
        }
      } else if (s == SurfaceLabel::kFloor) {
        ok = ok && floor.distance(p) < tol;
      } else if (s == SurfaceLabel::kRoller) {
        double dr = std::numeric_limits<double>::infinity();
        for (const Plane& r : roller) {
          dr = std::min(dr, r.distance(p));
        }
        ok = ok && dr < tol;
      } else {
        ok = false;
      }
      if (!ok && ++failures <= 5) {
        ADD_FAILURE() << "pixel (" << u << ", " << v << ") label " << static_cast<int>(s)
                      << " point " << p.transpose() << " off its surface by up to " << dmin;
      }
    }
  }
  EXPECT_EQ(failures, 0u);
  return checked;
}

TEST(AnalyticCloudGeometry, NoiseFreePixelsLieOnTheirSurfacesNominal) {
  AnalyticSceneConfig c = idealOddConfig();
  c.camera = croppedIntrinsics(CameraIntrinsics{}, 1201, 801);  // wide enough to see the floor
  const AnalyticCloud cloud = renderOk(c);
  EXPECT_EQ(expectPixelsOnSurfaces(c, cloud), cloud.frame.depth_m.size());
}

TEST(AnalyticCloudGeometry, NoiseFreePixelsLieOnTheirSurfacesPerturbed) {
  AnalyticSceneConfig c = idealOddConfig();
  c.camera = croppedIntrinsics(CameraIntrinsics{}, 1201, 801);
  const BilletPoseOffset poses[] = {
      {deg(10), 0, 0, 0},
      {0, deg(8), 0, 0},
      {0, 0, 0.03, 0},
      {0, 0, 0, 0.02},
      {deg(-7), deg(-5), -0.015, 0.01},
      {deg(30), deg(20), 0.0, 0.05},
  };
  for (const BilletPoseOffset& pose : poses) {
    SCOPED_TRACE(testing::Message() << "roll " << pose.roll_rad << " yaw " << pose.yaw_rad);
    const AnalyticCloud cloud = renderOk(c, pose);
    expectPixelsOnSurfaces(c, cloud);
  }
}

TEST(AnalyticCloudGeometry, RenderedFaceExtentMatchesTruthEdgesAtY0) {
  // Row cy of the odd frame is y_3d = 0: its face-A pixels span [xmin_a.x, xmax_a.x] to within a
  // pixel, for several poses.
  const AnalyticSceneConfig c = idealOddConfig();
  const BilletPoseOffset poses[] = {
      {0, 0, 0, 0}, {deg(12), 0, 0, 0}, {0, deg(15), 0.01, 0}, {deg(-9), deg(6), -0.02, 0.03}};
  for (const BilletPoseOffset& pose : poses) {
    const AnalyticCloud cloud = renderOk(c, pose);
    const CameraIntrinsics& k = cloud.frame.intrinsics;
    for (const SurfaceLabel face : {SurfaceLabel::kFaceA, SurfaceLabel::kFaceB}) {
      const FaceTruth& truth = face == SurfaceLabel::kFaceA ? cloud.face_a : cloud.face_b;
      double xlo = std::numeric_limits<double>::infinity();
      double xhi = -xlo;
      for (int u = 0; u < k.width; ++u) {
        const std::size_t i = idx(k, u, 300);
        if (cloud.surface[i] == face) {
          const double x = pointFromDepth(k, u, 300, cloud.ideal_depth_m[i]).x();
          xlo = std::min(xlo, x);
          xhi = std::max(xhi, x);
        }
      }
      // One pixel step moves the hit point by up to ~0.6 mm in x on these inclined faces.
      const double tol = 1e-3;
      EXPECT_NEAR(xlo, truth.xmin_at_y0.x(), tol) << "face " << static_cast<int>(face);
      EXPECT_NEAR(xhi, truth.xmax_at_y0.x(), tol) << "face " << static_cast<int>(face);
      EXPECT_NEAR(truth.xmin_at_y0.y(), 0.0, 1e-15);
      EXPECT_NEAR(truth.xmax_at_y0.y(), 0.0, 1e-15);
      EXPECT_LT(facePlane(truth).distance(truth.xmin_at_y0), 1e-15);
      EXPECT_LT(facePlane(truth).distance(truth.xmax_at_y0), 1e-15);
    }
  }
}

// ---- pose offsets ----------------------------------------------------------------------------

TEST(AnalyticCloudPose, RollTurnsNormalsAboutY) {
  for (const double roll_deg : {-20.0, -5.0, 3.0, 10.0, 40.0}) {
    const double roll = deg(roll_deg);
    const AnalyticCloud nominal = renderOk(idealOddConfig());
    const AnalyticCloud rolled = renderOk(idealOddConfig(), {roll, 0, 0, 0});
    for (const auto& [n0, n1] : {std::pair{nominal.face_a.normal, rolled.face_a.normal},
                                 std::pair{nominal.face_b.normal, rolled.face_b.normal}}) {
      EXPECT_NEAR(angleBetween(n0, n1), std::abs(roll), 1e-12);
      // Rotation axis +y for positive roll (world +Y = camera +y, right-handed).
      const Eigen::Vector3d axis = n0.cross(n1) / std::sin(roll);
      EXPECT_LT((axis - Eigen::Vector3d::UnitY()).norm(), 1e-9) << roll_deg;
    }
    EXPECT_NEAR(angleBetween(rolled.face_a.normal, rolled.face_b.normal), kPi / 2, 1e-12);
    // Ridge turns about the centre: toward -x_3d (world +X) for positive roll.
    const double h = 0.14 / kSqrt2;
    const Eigen::Vector3d ridge(-h * std::sin(roll), 0, 0.55 + h - h * std::cos(roll));
    EXPECT_LT((rolled.ridge_at_y0 - ridge).norm(), 1e-12) << roll_deg;
    EXPECT_LT((rolled.centre_at_y0 - nominal.centre_at_y0).norm(), 1e-15);
    // Roll alone keeps each face's y = 0 cut at L.
    EXPECT_NEAR((rolled.face_a.xmax_at_y0 - rolled.face_a.xmin_at_y0).norm(), 0.14, 1e-12);
  }
}

TEST(AnalyticCloudPose, YawLengthensTheY0CutOfEachFace) {
  // At yaw psi the axis is a = (sin psi, cos psi, 0) and face A's normal (-cos psi, sin psi, -1)
  // / sqrt 2. The plane y = 0 cuts the face along n x e_y ~ (1, 0, -cos psi); the cut crosses
  // the two edges (parallel to a, L apart) at angle theta with cos theta = sin psi /
  // sqrt(1 + cos^2 psi), so the chord is L / sin theta = L sqrt((1 + cos^2 psi) / 2) / cos psi.
  const double L = 0.14;
  for (const double yaw_deg : {-30.0, -10.0, 0.0, 2.0, 10.0, 25.0, 45.0}) {
    const double psi = deg(yaw_deg);
    const AnalyticCloud cloud = renderOk(idealOddConfig(), {0, psi, 0, 0});
    const double c = std::cos(psi);
    const double chord = L * std::sqrt((1 + c * c) / 2) / c;
    EXPECT_NEAR((cloud.face_a.xmax_at_y0 - cloud.face_a.xmin_at_y0).norm(), chord, 1e-12)
        << yaw_deg;
    EXPECT_NEAR((cloud.face_b.xmax_at_y0 - cloud.face_b.xmin_at_y0).norm(), chord, 1e-12)
        << yaw_deg;
    EXPECT_LT((cloud.ridge_direction - Eigen::Vector3d(std::sin(psi), c, 0)).norm(), 1e-15);
    EXPECT_LT((cloud.face_a.normal - Eigen::Vector3d(-c, std::sin(psi), -1) / kSqrt2).norm(),
              1e-15);
    // Yaw about the vertical through the centre keeps the ridge at y = 0 in place.
    EXPECT_LT((cloud.ridge_at_y0 - Eigen::Vector3d(0, 0, 0.55)).norm(), 1e-12);
    // Both normals stay perpendicular to the axis.
    EXPECT_NEAR(cloud.face_a.normal.dot(cloud.ridge_direction), 0.0, 1e-15);
    EXPECT_NEAR(cloud.face_b.normal.dot(cloud.ridge_direction), 0.0, 1e-15);
  }
}

TEST(AnalyticCloudPose, LateralMovesTheRidgeToMinusX) {
  const AnalyticSceneConfig c = idealOddConfig();
  for (const double lateral : {-0.03, 0.012, 0.04}) {
    const AnalyticCloud cloud = renderOk(c, {0, 0, lateral, 0});
    EXPECT_LT((cloud.ridge_at_y0 - Eigen::Vector3d(-lateral, 0, 0.55)).norm(), 1e-15);
    EXPECT_NEAR(cloud.centre_at_y0.x(), -lateral, 1e-15);
    // In the image: the shallowest billet pixel of row y = 0 sits at x = -lateral.
    const CameraIntrinsics& k = cloud.frame.intrinsics;
    int best_u = 0;
    for (int u = 1; u < k.width; ++u) {
      if (cloud.ideal_depth_m[idx(k, u, 300)] < cloud.ideal_depth_m[idx(k, best_u, 300)]) {
        best_u = u;
      }
    }
    const Eigen::Vector3d p =
        pointFromDepth(k, best_u, 300, cloud.ideal_depth_m[idx(k, best_u, 300)]);
    EXPECT_NEAR(p.x(), -lateral, 0.55 / k.fx_px) << lateral;
    EXPECT_NEAR(p.z(), 0.55, 0.55 / k.fx_px) << lateral;
  }
}

TEST(AnalyticCloudPose, HeightMovesTheRidgeToMinusZ) {
  const AnalyticSceneConfig c = idealOddConfig();
  for (const double height : {-0.02, 0.005, 0.05}) {
    const AnalyticCloud cloud = renderOk(c, {0, 0, 0, height});
    EXPECT_LT((cloud.ridge_at_y0 - Eigen::Vector3d(0, 0, 0.55 - height)).norm(), 1e-15);
    EXPECT_NEAR(cloud.ideal_depth_m[idx(cloud.frame.intrinsics, 400, 300)], 0.55 - height, 1e-12);
    EXPECT_NEAR(cloud.face_a.offset_m, (0.55 - height) / kSqrt2, 1e-15);
  }
}

TEST(AnalyticCloudScene, BilletHeadEndsTheFaces) {
  AnalyticSceneConfig c = idealOddConfig();
  c.billet_head_enabled = true;
  c.billet_head_y_m = 0.06;
  const AnalyticCloud cloud = renderOk(c);
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  std::size_t faces = 0;
  for (int v = 0; v < k.height; ++v) {
    for (int u = 0; u < k.width; ++u) {
      const std::size_t i = idx(k, u, v);
      if (cloud.surface[i] == SurfaceLabel::kFaceA || cloud.surface[i] == SurfaceLabel::kFaceB) {
        ++faces;
        EXPECT_LE(pointFromDepth(k, u, v, cloud.ideal_depth_m[i]).y(), 0.06 + 1e-12);
      }
    }
  }
  EXPECT_GT(faces, 10000u);
  // Past the head the centre column looks into the roller's groove.
  EXPECT_EQ(cloud.surface[idx(k, 400, 600)], SurfaceLabel::kRoller);
  EXPECT_NEAR(cloud.ideal_depth_m[idx(k, 400, 600)], 0.55 + 0.14 * kSqrt2, 1e-12);
}

TEST(AnalyticCloudScene, RangeGateDropsTheFloor) {
  AnalyticSceneConfig c = idealOddConfig();
  c.max_range_m = 1.0;
  const AnalyticCloud cloud = renderOk(c);
  std::size_t valid = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    if (!std::isnan(cloud.frame.depth_m[i])) {
      ++valid;
      EXPECT_LE(cloud.frame.depth_m[i], 1.0f);
    }
    EXPECT_NE(cloud.surface[i], SurfaceLabel::kFloor);
  }
  EXPECT_GT(valid, 100000u);
  EXPECT_LT(valid, cloud.frame.depth_m.size());
}

// ---- sensor effects --------------------------------------------------------------------------

TEST(AnalyticCloudEffects, GrazingDropoutFollowsIncidence) {
  AnalyticSceneConfig c = idealOddConfig();
  c.grazing_dropout_enabled = true;
  c.grazing_angle_rad = deg(47.0);  // cuts through the faces' ~45 degree incidence
  const AnalyticCloud cloud = renderOk(c);
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  std::size_t dropped = 0;
  std::size_t kept = 0;
  for (int v = 0; v < k.height; ++v) {
    for (int u = 0; u < k.width; ++u) {
      const std::size_t i = idx(k, u, v);
      const SurfaceLabel s = cloud.surface[i];
      Eigen::Vector3d n;
      if (s == SurfaceLabel::kFaceA) {
        n = cloud.face_a.normal;
      } else if (s == SurfaceLabel::kFaceB) {
        n = cloud.face_b.normal;
      } else if (s == SurfaceLabel::kFloor) {
        n = -Eigen::Vector3d::UnitZ();
      } else {
        continue;
      }
      const Eigen::Vector3d ray = pointFromDepth(k, u, v, 1.0);
      const double incidence = angleBetween(-ray, n);
      if (std::abs(incidence - c.grazing_angle_rad) < 1e-9) {
        continue;
      }
      const bool expect_drop = incidence > c.grazing_angle_rad;
      ASSERT_EQ(std::isnan(cloud.frame.depth_m[i]), expect_drop) << u << ", " << v;
      (expect_drop ? dropped : kept) += 1;
    }
  }
  EXPECT_GT(dropped, 10000u);
  EXPECT_GT(kept, 10000u);
}

/// Pixels with a noise-free depth, and their count.
std::size_t countValid(const AnalyticCloud& cloud) {
  return static_cast<std::size_t>(std::count_if(cloud.ideal_depth_m.begin(),
                                                cloud.ideal_depth_m.end(),
                                                [](double z) { return !std::isnan(z); }));
}

void expectFraction(std::size_t hits, std::size_t n, double p, const char* what) {
  ASSERT_GT(n, 0u);
  const double measured = static_cast<double>(hits) / static_cast<double>(n);
  const double sd = std::sqrt(p * (1 - p) / static_cast<double>(n));
  EXPECT_NEAR(measured, p, 5 * sd + 1e-12) << what << " over " << n << " pixels";
}

TEST(AnalyticCloudEffects, DropoutFraction) {
  for (const double fraction : {0.05, 0.3}) {
    AnalyticSceneConfig c = idealOddConfig();
    c.dropout_enabled = true;
    c.dropout_fraction = fraction;
    const AnalyticCloud cloud = renderOk(c, {}, 7);
    std::size_t lost = 0;
    for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
      if (std::isnan(cloud.ideal_depth_m[i])) {
        EXPECT_TRUE(std::isnan(cloud.frame.depth_m[i]));
      } else if (std::isnan(cloud.frame.depth_m[i])) {
        ++lost;
      } else {
        EXPECT_EQ(cloud.frame.depth_m[i], static_cast<float>(cloud.ideal_depth_m[i]));
      }
    }
    expectFraction(lost, countValid(cloud), fraction, "dropout");
  }
}

TEST(AnalyticCloudEffects, OutlierFractionAndRange) {
  AnalyticSceneConfig c = idealOddConfig();
  c.outliers_enabled = true;
  c.outlier_fraction = 0.01;
  const AnalyticCloud cloud = renderOk(c, {}, 11);
  std::size_t outliers = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    const float z = cloud.frame.depth_m[i];
    if (std::isnan(cloud.ideal_depth_m[i])) {
      continue;
    }
    ASSERT_FALSE(std::isnan(z));
    if (std::abs(z - cloud.ideal_depth_m[i]) > 1e-6) {
      ++outliers;
      EXPECT_GE(z, 0.3f);
      EXPECT_LE(z, 1.2f);
    }
  }
  // An outlier lands within 1e-6 m of the true depth with probability ~2e-6: ignored.
  expectFraction(outliers, countValid(cloud), 0.01, "outliers");
}

TEST(AnalyticCloudEffects, DropoutAndOutliersTogether) {
  AnalyticSceneConfig c = idealOddConfig();
  c.dropout_enabled = true;
  c.outliers_enabled = true;
  c.dropout_fraction = 0.05;
  c.outlier_fraction = 0.02;
  const AnalyticCloud cloud = renderOk(c, {}, 3);
  std::size_t lost = 0;
  std::size_t outliers = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    if (std::isnan(cloud.ideal_depth_m[i])) {
      continue;
    }
    const float z = cloud.frame.depth_m[i];
    if (std::isnan(z)) {
      ++lost;
    } else if (std::abs(z - cloud.ideal_depth_m[i]) > 1e-6) {
      ++outliers;
    }
  }
  const std::size_t n = countValid(cloud);
  expectFraction(lost, n, 0.05, "dropout");
  expectFraction(outliers, n, 0.02, "outliers");
}

TEST(AnalyticCloudEffects, NoiseStandardDeviationOnAFace) {
  AnalyticSceneConfig c = idealOddConfig();
  c.noise_enabled = true;
  c.noise_sigma_m = 1e-4;
  const AnalyticCloud cloud = renderOk(c, {}, 5);
  double sum = 0;
  double sum2 = 0;
  std::size_t n = 0;
  std::size_t within1 = 0;
  std::size_t within2 = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    if (cloud.surface[i] != SurfaceLabel::kFaceA) {
      continue;
    }
    const double r = static_cast<double>(cloud.frame.depth_m[i]) - cloud.ideal_depth_m[i];
    sum += r;
    sum2 += r * r;
    ++n;
    within1 += std::abs(r) < 1e-4;
    within2 += std::abs(r) < 2e-4;
  }
  ASSERT_GT(n, 50000u);
  const double count = static_cast<double>(n);
  const double mean = sum / count;
  const double sd = std::sqrt(sum2 / count - mean * mean);
  EXPECT_NEAR(sd, 1e-4, 1e-5);  // within 10 %
  EXPECT_NEAR(mean, 0.0, 5 * 1e-4 / std::sqrt(count));
  // Gaussian shape: 68.3 % within 1 sigma, 95.4 % within 2.
  EXPECT_NEAR(static_cast<double>(within1) / count, 0.6827, 0.01);
  EXPECT_NEAR(static_cast<double>(within2) / count, 0.9545, 0.005);
}

TEST(AnalyticCloudEffects, NoiseGrowsWithDepthSquared) {
  AnalyticSceneConfig c = idealOddConfig();
  c.camera = croppedIntrinsics(CameraIntrinsics{}, 1201, 401);  // sees the floor beside the billet
  c.noise_enabled = true;
  c.noise_sigma_m = 1e-4;
  c.noise_grows_with_depth_squared = true;
  const AnalyticCloud cloud = renderOk(c, {}, 9);
  double sum2_floor = 0;
  std::size_t n_floor = 0;
  double sum2_norm = 0;  // residual / sigma(z) on the faces
  std::size_t n_face = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    const double z = cloud.ideal_depth_m[i];
    const double r = static_cast<double>(cloud.frame.depth_m[i]) - z;
    if (cloud.surface[i] == SurfaceLabel::kFloor) {
      sum2_floor += r * r;
      ++n_floor;
    } else if (cloud.surface[i] == SurfaceLabel::kFaceA ||
               cloud.surface[i] == SurfaceLabel::kFaceB) {
      const double sigma = 1e-4 * (z / 0.55) * (z / 0.55);
      sum2_norm += (r / sigma) * (r / sigma);
      ++n_face;
    }
  }
  ASSERT_GT(n_floor, 10000u);
  ASSERT_GT(n_face, 10000u);
  const double expected_floor = 1e-4 * (1.5 / 0.55) * (1.5 / 0.55);
  EXPECT_NEAR(std::sqrt(sum2_floor / static_cast<double>(n_floor)), expected_floor,
              0.1 * expected_floor);
  EXPECT_NEAR(std::sqrt(sum2_norm / static_cast<double>(n_face)), 1.0, 0.1);
}

TEST(AnalyticCloudEffects, QuantizationStep) {
  AnalyticSceneConfig c = idealOddConfig();
  c.noise_enabled = true;
  c.quantization_step_m = 1e-3;
  const AnalyticCloud cloud = renderOk(c, {}, 2);
  std::size_t valid = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    const double z = cloud.frame.depth_m[i];
    if (std::isnan(z)) {
      continue;
    }
    ++valid;
    const double steps = z / 1e-3;
    ASSERT_NEAR(steps, std::round(steps), 1e-3) << z;
    ASSERT_NEAR(z, cloud.ideal_depth_m[i], 0.5e-3 + 6e-4);  // half a step + 6 sigma
  }
  EXPECT_GT(valid, 100000u);
}

TEST(AnalyticCloudEffects, FlyingPixelsOnlyAtDepthEdges) {
  AnalyticSceneConfig c = idealOddConfig();
  c.camera = croppedIntrinsics(CameraIntrinsics{}, 1201, 601);
  c.flying_pixels_enabled = true;
  const AnalyticCloud cloud = renderOk(c, {deg(5), deg(3), 0.01, 0}, 4);
  const CameraIntrinsics& k = cloud.frame.intrinsics;
  std::size_t candidates = 0;
  std::size_t flying = 0;
  for (int v = 0; v < k.height; ++v) {
    for (int u = 0; u < k.width; ++u) {
      const std::size_t i = idx(k, u, v);
      const double z = cloud.ideal_depth_m[i];
      if (std::isnan(z)) {
        continue;
      }
      double lo = z;
      double hi = z;
      const int du[] = {-1, 1, 0, 0};
      const int dv[] = {0, 0, -1, 1};
      for (int n = 0; n < 4; ++n) {
        const int uu = u + du[n];
        const int vv = v + dv[n];
        if (uu < 0 || vv < 0 || uu >= k.width || vv >= k.height) {
          continue;
        }
        const double zn = cloud.ideal_depth_m[idx(k, uu, vv)];
        if (!std::isnan(zn)) {
          lo = std::min(lo, zn);
          hi = std::max(hi, zn);
        }
      }
      const bool edge = hi - lo > c.flying_jump_threshold_m;
      const float out = cloud.frame.depth_m[i];
      const bool changed = !sameBits(out, static_cast<float>(z));
      candidates += edge;
      if (changed) {
        ++flying;
        EXPECT_TRUE(edge) << "flying pixel away from an edge at " << u << ", " << v;
        EXPECT_GE(out, static_cast<float>(lo));
        EXPECT_LE(out, static_cast<float>(hi));
      }
    }
  }
  EXPECT_GT(candidates, 2000u);
  expectFraction(flying, candidates, c.flying_probability, "flying among edge pixels");
}

TEST(AnalyticCloudEffects, DefaultEffectsStayNearTheTruth) {
  // All default effects at once, nominal pose: every valid pixel is either an outlier within
  // its range, a flying pixel at an edge, or within 6 sigma of the truth.
  AnalyticSceneConfig c;
  c.camera = oddCamera();
  const AnalyticCloud cloud = renderOk(c, {}, 21);
  std::size_t near = 0;
  std::size_t valid = 0;
  for (std::size_t i = 0; i < cloud.frame.depth_m.size(); ++i) {
    const float z = cloud.frame.depth_m[i];
    if (std::isnan(z)) {
      continue;
    }
    ++valid;
    ASSERT_FALSE(std::isnan(cloud.ideal_depth_m[i]));
    const bool is_near = std::abs(z - cloud.ideal_depth_m[i]) < 6e-4;
    near += is_near;
    if (!is_near) {
      EXPECT_NE(cloud.effects[i] & (kEffectOutlier | kEffectFlying), 0);
    }
  }
  EXPECT_GT(static_cast<double>(near) / static_cast<double>(valid), 0.97);
}

// ---- determinism -----------------------------------------------------------------------------

bool identicalDepth(const DepthFrame& a, const DepthFrame& b) {
  return a.depth_m.size() == b.depth_m.size() &&
         std::memcmp(a.depth_m.data(), b.depth_m.data(), a.depth_m.size() * sizeof(float)) == 0;
}

TEST(AnalyticCloudDeterminism, SameSeedSameBitsOtherSeedOtherBits) {
  AnalyticSceneConfig c;  // every default effect on
  c.camera = croppedIntrinsics(CameraIntrinsics{}, 800, 400);
  const BilletPoseOffset pose{deg(4), deg(-2), 0.005, 0.003};
  const AnalyticCloud a = renderOk(c, pose, 42);
  const AnalyticCloud b = renderOk(c, pose, 42);
  const AnalyticCloud other = renderOk(c, pose, 43);
  EXPECT_TRUE(identicalDepth(a.frame, b.frame));
  EXPECT_FALSE(identicalDepth(a.frame, other.frame));
  std::size_t differing = 0;
  for (std::size_t i = 0; i < a.frame.depth_m.size(); ++i) {
    differing += !sameBits(a.frame.depth_m[i], other.frame.depth_m[i]);
  }
  EXPECT_GT(differing, a.frame.depth_m.size() / 2);  // noise differs nearly everywhere
}

TEST(AnalyticCloudDeterminism, EffectsDrawFromSeparateStreams) {
  // Switching dropout on or off leaves the noise of the surviving pixels unchanged.
  AnalyticSceneConfig c = idealOddConfig();
  c.noise_enabled = true;
  const AnalyticCloud plain = renderOk(c, {}, 8);
  c.dropout_enabled = true;
  const AnalyticCloud dropped = renderOk(c, {}, 8);
  std::size_t compared = 0;
  for (std::size_t i = 0; i < plain.frame.depth_m.size(); ++i) {
    if (!std::isnan(dropped.frame.depth_m[i])) {
      ++compared;
      ASSERT_TRUE(sameBits(plain.frame.depth_m[i], dropped.frame.depth_m[i])) << i;
    }
  }
  EXPECT_GT(compared, plain.frame.depth_m.size() / 2);
}

TEST(AnalyticCloudDeterminism, GroundTruthCanBeLeftOut) {
  AnalyticSceneConfig c;
  c.camera = oddCamera();
  const AnalyticCloud with = renderOk(c, {}, 5);
  c.keep_ground_truth = false;
  const AnalyticCloud without = renderOk(c, {}, 5);
  EXPECT_TRUE(without.ideal_depth_m.empty());
  EXPECT_TRUE(without.surface.empty());
  EXPECT_TRUE(without.effects.empty());
  EXPECT_TRUE(identicalDepth(with.frame, without.frame));
  EXPECT_EQ(with.ideal_depth_m.size(), with.frame.depth_m.size());
}

}  // namespace
}  // namespace billetmark::sim
