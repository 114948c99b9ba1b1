// The SIFT-like descriptor (Eqs. 2-3) on generated pairs: a square UV view of the flaw start
// (bright particle line) against an oblique 3D-camera view of the cleaned face (faint crack),
// through lighting, noise, rotation and scale; and the OpenCV SIFT baseline beside it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "mt_generator.hpp"
#include "pipeline/descriptor.hpp"
#include "pipeline/point_cloud.hpp"

namespace bm = billetmark;
using bm::pipeline::Descriptor;
using bm::pipeline::DescriptorConfig;
using bm::pipeline::FaceGrid;
using bm::pipeline::FacePlaneView;
using bm::pipeline::FaceToImage;
using bm::pipeline::PinholeIntrinsics;
using bm::pipeline::PointCloud;
using bm::testing::ObliqueViewConfig;
using bm::testing::UvViewConfig;

namespace {

constexpr double kStartAcross = 41.7, kStartAlong = 812.4;
constexpr std::uint64_t kTexture = 2024;

FaceGrid uvPatch(const DescriptorConfig& cfg, const UvViewConfig& uv = {}) {
  const int n = bm::pipeline::patchSamples(cfg);
  const int px = static_cast<int>(std::ceil(n * cfg.sample_mm / uv.mm_per_px)) + 8;
  const cv::Mat img = bm::testing::renderUvView(kStartAcross, kStartAlong, px, px, uv, kTexture);
  FaceToImage map;
  map.col0 = 0.5 * (px - 1);
  map.row0 = 0.5 * (px - 1);
  map.dcol_dacross = 1.0 / uv.mm_per_px;
  map.drow_dalong = 1.0 / uv.mm_per_px;
  return bm::pipeline::sampleImage(img, map, n, n, cfg.sample_mm);
}

Descriptor uvDescriptor(const DescriptorConfig& cfg, const UvViewConfig& uv = {}) {
  std::string note;
  auto d = bm::pipeline::computeDescriptor(uvPatch(cfg, uv), cfg, &note);
  EXPECT_TRUE(d.has_value()) << note;
  return d.value_or(Descriptor{});
}

struct Trial {
  bool matched = false;
  double error_mm = 1e9;       ///< P_sif error when matched
  double best_error_mm = 1e9;  ///< error of the best window position, matched or not
  double distance = 0;
};

/// The oblique view, searched around a projection point that is off by (2.1, -1.7) mm.
FacePlaneView searchView(const bm::testing::ObliqueView& v) {
  FacePlaneView view;
  view.axis_across = v.axis_across;
  view.axis_along = v.axis_along;
  view.origin = v.start_cam_m + 1e-3 * (2.1 * v.axis_across - 1.7 * v.axis_along);
  return view;
}

PointCloud planeCloud(const bm::testing::ObliqueView& v, const ObliqueViewConfig& c) {
  // Organized depth of the face plane (exact), for the matched point's depth.
  const double t = c.tilt_deg * M_PI / 180.0;
  const Eigen::Vector3d n(-std::sin(t), 0.0, -std::cos(t));
  std::vector<float> depth(static_cast<size_t>(c.width) * c.height);
  for (int r = 0; r < c.height; ++r) {
    for (int u = 0; u < c.width; ++u) {
      const Eigen::Vector3d ray((u - v.cx_px) / v.fx_px, (r - v.cy_px) / v.fy_px, 1.0);
      depth[static_cast<size_t>(r) * c.width + u] =
          static_cast<float>(n.dot(v.start_cam_m) / n.dot(ray));
    }
  }
  PinholeIntrinsics k{v.fx_px, v.fy_px, v.cx_px, v.cy_px};
  return bm::pipeline::cloudFromDepth(depth, c.width, c.height, k);
}

Trial runTrial(const ObliqueViewConfig& oc, const DescriptorConfig& cfg = {},
               const UvViewConfig& uv = {}) {
  const Descriptor d2d = uvDescriptor(cfg, uv);
  const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, oc, kTexture);
  const PointCloud cloud = planeCloud(v, oc);
  const FacePlaneView view = searchView(v);
  const auto loc = bm::pipeline::locateByDescriptor(d2d, view, v.intensity, cloud, cfg);
  Trial t;
  t.matched = loc.ok;
  t.distance = loc.match.distance;
  if (loc.ok) t.error_mm = 1e3 * (loc.point_cam_m - v.start_cam_m).norm();
  t.best_error_mm =
      1e3 * (view.pointAt(loc.match.across_mm, loc.match.along_mm) - v.start_cam_m).norm();
  return t;
}

Trial runSiftTrial(const ObliqueViewConfig& oc, const DescriptorConfig& cfg = {}) {
  const FaceGrid patch = uvPatch(cfg);
  const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, oc, kTexture);
  const FacePlaneView view = searchView(v);
  PinholeIntrinsics k{v.fx_px, v.fy_px, v.cx_px, v.cy_px};
  const FaceGrid region = bm::pipeline::sampleOblique(
      v.intensity, k, view, bm::pipeline::searchSamplesAcross(cfg),
      bm::pipeline::searchSamplesAlong(cfg), cfg.sample_mm);
  const auto m = bm::pipeline::matchSiftBaseline(patch, region, cfg);
  Trial t;
  t.matched = m.matched;
  t.distance = m.distance;
  const Eigen::Vector3d p = view.pointAt(m.across_mm, m.along_mm);
  t.best_error_mm = 1e3 * (p - v.start_cam_m).norm();
  if (t.matched) t.error_mm = t.best_error_mm;
  return t;
}

}  // namespace

TEST(Descriptor, HasTwoComponentsPerSubdivisionAndUnitLength) {
  DescriptorConfig cfg;
  cfg.grid = 3;
  const Descriptor d = uvDescriptor(cfg);
  ASSERT_EQ(d.values.size(), 18u);
  double n2 = 0;
  for (float v : d.values) n2 += v * v;
  EXPECT_NEAR(n2, 1.0, 1e-5);
  EXPECT_EQ(bm::pipeline::descriptorDistance(d, d), 0.0);
}

TEST(Descriptor, AFlatPatchHasNoDescriptor) {
  DescriptorConfig cfg;
  const int n = bm::pipeline::patchSamples(cfg);
  FaceGrid flat;
  flat.cols = flat.rows = n;
  flat.pitch_mm = cfg.sample_mm;
  flat.values.assign(static_cast<size_t>(n) * n, 50.0f);
  std::string note;
  EXPECT_FALSE(bm::pipeline::computeDescriptor(flat, cfg, &note).has_value());
  EXPECT_NE(note.find("texture"), std::string::npos);
}

TEST(Descriptor, APatchWithMissingSamplesIsRefused) {
  DescriptorConfig cfg;
  FaceGrid g = uvPatch(cfg);
  for (size_t i = 0; i < g.values.size() / 4; ++i) g.values[i] = NAN;
  std::string note;
  EXPECT_FALSE(bm::pipeline::computeDescriptor(g, cfg, &note).has_value());
  EXPECT_NE(note.find("valid"), std::string::npos);
}

TEST(Descriptor, DistancesOfIncomparableDescriptorsAreInfinite) {
  DescriptorConfig a, b;
  b.grid = 3;
  EXPECT_TRUE(std::isinf(bm::pipeline::descriptorDistance(uvDescriptor(a), uvDescriptor(b))));
}

TEST(Descriptor, FindsTheStartInTheObliqueViewOfTheCleanedFace) {
  const Trial t = runTrial(ObliqueViewConfig{});
  ASSERT_TRUE(t.matched) << "distance " << t.distance;
  EXPECT_LE(t.error_mm, 0.5);
}

TEST(Descriptor, SurvivesLightingGainOffsetGammaAndNoise) {
  struct Case { double gain, offset, gamma, noise; };
  for (const Case c : {Case{0.6, 0, 1, 2}, Case{1.3, -20, 1, 2}, Case{1, 30, 1, 2},
                       Case{1, 0, 0.6, 2}, Case{1, 0, 1.6, 2}, Case{0.8, 15, 1.4, 6}}) {
    ObliqueViewConfig oc;
    oc.gain = c.gain;
    oc.offset = c.offset;
    oc.gamma = c.gamma;
    oc.noise = c.noise;
    const Trial t = runTrial(oc);
    EXPECT_TRUE(t.matched) << "gain " << c.gain << " offset " << c.offset << " gamma " << c.gamma;
    EXPECT_LE(t.error_mm, 0.5) << "gain " << c.gain << " offset " << c.offset << " gamma "
                               << c.gamma << " noise " << c.noise;
  }
}

TEST(Descriptor, SurvivesScaleOfFivePercent) {
  for (double s : {0.95, 1.05}) {
    ObliqueViewConfig oc;
    oc.scale = s;
    const Trial t = runTrial(oc);
    EXPECT_TRUE(t.matched) << "scale " << s;
    EXPECT_LE(t.error_mm, 0.5) << "scale " << s;
  }
}

TEST(Descriptor, HoldsHalfAMillimetreUpToThreeDegreesOfRotation) {
  for (double deg : {-3.0, -1.5, 1.0, 2.0, 3.0}) {
    ObliqueViewConfig oc;
    oc.rotation_deg = deg;
    const Trial t = runTrial(oc);
    EXPECT_TRUE(t.matched) << deg << " deg";
    EXPECT_LE(t.error_mm, 0.5) << deg << " deg";
  }
}

TEST(Descriptor, MatchedPointTakesItsDepthFromTheCloud) {
  DescriptorConfig cfg;
  ObliqueViewConfig oc;
  const Descriptor d2d = uvDescriptor(cfg);
  const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, oc, kTexture);
  const auto loc = bm::pipeline::locateByDescriptor(d2d, searchView(v), v.intensity,
                                                    planeCloud(v, oc), cfg);
  ASSERT_TRUE(loc.ok) << loc.message;
  EXPECT_TRUE(loc.from_depth);
  // Without a cloud of the right kind the plane point is used.
  PointCloud unorganized = planeCloud(v, oc);
  unorganized.height = 1;
  unorganized.width = static_cast<int>(unorganized.points.size());
  const auto loc2 = bm::pipeline::locateByDescriptor(d2d, searchView(v), v.intensity, unorganized, cfg);
  ASSERT_TRUE(loc2.ok);
  EXPECT_FALSE(loc2.from_depth);
  EXPECT_LE(1e3 * (loc2.point_cam_m - v.start_cam_m).norm(), 0.5);
  // No intrinsics: a clear refusal.
  PointCloud bare = planeCloud(v, oc);
  bare.intrinsics.reset();
  const auto loc3 = bm::pipeline::locateByDescriptor(d2d, searchView(v), v.intensity, bare, cfg);
  EXPECT_FALSE(loc3.ok);
  EXPECT_NE(loc3.message.find("intrinsics"), std::string::npos);
}

TEST(Descriptor, AnUnrelatedSurfaceDoesNotMatch) {
  DescriptorConfig cfg;
  const Descriptor d2d = uvDescriptor(cfg);
  ObliqueViewConfig oc;
  const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, oc, kTexture + 99);
  // Other steel, and no crack in view: the best distance must stay above h1.
  ObliqueViewConfig no_crack = oc;
  no_crack.crack = 0;
  const auto w = bm::testing::renderObliqueView(kStartAcross + 300, kStartAlong, no_crack, kTexture + 99);
  const auto loc = bm::pipeline::locateByDescriptor(d2d, searchView(w), w.intensity, planeCloud(w, oc), cfg);
  EXPECT_FALSE(loc.ok) << "distance " << loc.match.distance;
  EXPECT_NE(loc.message.find("h1"), std::string::npos);
}

// Eq. 3 decides the match on the coarse D (4 x 4 cells of 3 mm); the fine D (8 x 8 over the
// same patch) then places it. Over textures and sub-sample phases of the search, the fine
// placement is closer to the true start, and the decision (matched, distance) is the coarse
// one's, unchanged.
TEST(Descriptor, TheFineDescriptorPlacesTheMatchTheCoarseOneDecides) {
  DescriptorConfig fine_cfg;
  const int refine = fine_cfg.refine_grid;
  ASSERT_EQ(refine, 8);
  DescriptorConfig coarse_cfg = fine_cfg;
  coarse_cfg.refine_grid = 0;
  const Descriptor d_fine = uvDescriptor(fine_cfg);
  const Descriptor d_coarse = uvDescriptor(coarse_cfg);
  EXPECT_EQ(d_fine.fine_grid, refine);
  EXPECT_EQ(d_fine.fine.size(), static_cast<size_t>(2 * refine * refine));
  EXPECT_TRUE(d_coarse.fine.empty());
  EXPECT_EQ(d_fine.values, d_coarse.values);  // the coarse D is the same either way

  double err_fine = 0, err_coarse = 0;
  int n = 0, closer = 0;
  for (int seed = 31; seed < 37; ++seed) {
    for (double phase : {0.0, 0.1, 0.2, 0.3}) {  // mm, against the 0.4 mm sampling
      ObliqueViewConfig oc;
      oc.seed = static_cast<std::uint64_t>(seed);
      oc.noise = 4.0;
      const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, oc, kTexture);
      FacePlaneView view = searchView(v);
      view.origin += 1e-3 * phase * (v.axis_across + v.axis_along);
      const PointCloud cloud = planeCloud(v, oc);
      const auto f = bm::pipeline::locateByDescriptor(d_fine, view, v.intensity, cloud, fine_cfg);
      const auto c = bm::pipeline::locateByDescriptor(d_coarse, view, v.intensity, cloud, coarse_cfg);
      EXPECT_EQ(f.ok, c.ok) << "seed " << seed << " phase " << phase;
      EXPECT_DOUBLE_EQ(f.match.distance, c.match.distance);
      EXPECT_DOUBLE_EQ(f.match.coarse_across_mm, c.match.across_mm);
      EXPECT_DOUBLE_EQ(f.match.coarse_along_mm, c.match.along_mm);
      EXPECT_FALSE(c.match.refined);
      if (!f.ok || !c.ok) continue;
      EXPECT_TRUE(f.match.refined);
      // Within refine_half_mm of the coarse match: a fine nearest on its window's edge (which
      // with the parabola and the coarse match's own sub-sample part could lie up to 0.4 mm
      // beyond) keeps the coarse position.
      EXPECT_LE(std::abs(f.match.across_mm - f.match.coarse_across_mm), fine_cfg.refine_half_mm + 1e-9);
      EXPECT_LE(std::abs(f.match.along_mm - f.match.coarse_along_mm), fine_cfg.refine_half_mm + 1e-9);
      const double ef = 1e3 * (f.point_cam_m - v.start_cam_m).norm();
      const double ec = 1e3 * (c.point_cam_m - v.start_cam_m).norm();
      err_fine += ef;
      err_coarse += ec;
      closer += ef < ec;
      ++n;
    }
  }
  ASSERT_GE(n, 18) << "too few matches to compare";
  err_fine /= n;
  err_coarse /= n;
  std::printf("P_sif error over %d matches: coarse %.3f mm, refined %.3f mm (closer in %d)\n", n, err_coarse,
              err_fine, closer);
  EXPECT_LT(err_fine, 0.75 * err_coarse);
}

// The start's patch searched for in the image it was cut from, shifted by whole samples: the
// fine D must place it exactly there. Fine cells that do not fill the patch (7 x 4 of its 32
// samples, 8 x 3 of 28) start inside it, and the fine D_2d and the search's fine D must start
// at the same offset, or the fine nearest moves by it.
struct FineLayoutCase {
  int refine_grid;
  double cell_mm;
};
class FineDescriptorLayout : public ::testing::TestWithParam<FineLayoutCase> {};
INSTANTIATE_TEST_SUITE_P(Descriptor, FineDescriptorLayout,
                         ::testing::Values(FineLayoutCase{8, 3.0}, FineLayoutCase{7, 3.0}, FineLayoutCase{8, 2.8}),
                         [](const auto& info) {
                           return "RefineGrid" + std::to_string(info.param.refine_grid) + "Cell" +
                                  std::to_string(static_cast<int>(std::lround(info.param.cell_mm * 10)));
                         });

TEST_P(FineDescriptorLayout, FindsThePatchInItsOwnImageWhereItIs) {
  DescriptorConfig cfg;
  cfg.refine_grid = GetParam().refine_grid;
  cfg.cell_mm = GetParam().cell_mm;
  ASSERT_EQ(cfg.validate(), "");
  const UvViewConfig uv;
  const Descriptor d2d = uvDescriptor(cfg, uv);
  ASSERT_EQ(d2d.fine_grid, cfg.refine_grid);
  const int na = bm::pipeline::searchSamplesAcross(cfg), nl = bm::pipeline::searchSamplesAlong(cfg);
  const int px = static_cast<int>(std::ceil(std::max(na, nl) * cfg.sample_mm / uv.mm_per_px)) + 40;
  const cv::Mat img = bm::testing::renderUvView(kStartAcross, kStartAlong, px, px, uv, kTexture);
  for (const auto& [da, dl] : {std::pair{1.2, -0.8}, std::pair{-2.0, 2.4}, std::pair{0.4, 0.0}}) {
    // The region centred da, dl mm from the start: the start lies at -da, -dl in it.
    FaceToImage map;
    map.col0 = 0.5 * (px - 1) + da / uv.mm_per_px;
    map.row0 = 0.5 * (px - 1) + dl / uv.mm_per_px;
    map.dcol_dacross = map.drow_dalong = 1.0 / uv.mm_per_px;
    const FaceGrid region = bm::pipeline::sampleImage(img, map, na, nl, cfg.sample_mm);
    const auto m = bm::pipeline::matchDescriptor(d2d, region, cfg);
    ASSERT_TRUE(m.matched) << m.message;
    EXPECT_TRUE(m.refined);
    EXPECT_NEAR(m.across_mm, -da, 0.05) << "shift " << da << ", " << dl;
    EXPECT_NEAR(m.along_mm, -dl, 0.05) << "shift " << da << ", " << dl;
  }
}

// A fine D_2d whose best place lies 2 mm from the coarse one's, beyond the refinement's 1.2 mm:
// its nearest in the window is on the window's edge, and the coarse position is kept. With a
// window that reaches it, the fine D places the match there.
TEST(Descriptor, AFineNearestOnTheWindowsEdgeKeepsTheCoarsePosition) {
  DescriptorConfig cfg;
  const UvViewConfig uv;
  const int n = bm::pipeline::patchSamples(cfg);
  const int na = bm::pipeline::searchSamplesAcross(cfg), nl = bm::pipeline::searchSamplesAlong(cfg);
  const int px = static_cast<int>(std::ceil(std::max(na, nl) * cfg.sample_mm / uv.mm_per_px)) + 40;
  const cv::Mat img = bm::testing::renderUvView(kStartAcross, kStartAlong, px, px, uv, kTexture);
  auto grid = [&](double across_mm, int cols, int rows) {
    FaceToImage map;
    map.col0 = 0.5 * (px - 1) + across_mm / uv.mm_per_px;
    map.row0 = 0.5 * (px - 1);
    map.dcol_dacross = map.drow_dalong = 1.0 / uv.mm_per_px;
    return bm::pipeline::sampleImage(img, map, cols, rows, cfg.sample_mm);
  };
  const auto at_start = bm::pipeline::computeDescriptor(grid(0.0, n, n), cfg);
  const auto beside = bm::pipeline::computeDescriptor(grid(2.0, n, n), cfg);
  ASSERT_TRUE(at_start && beside);
  Descriptor mixed = *at_start;
  mixed.fine = beside->fine;
  const FaceGrid region = grid(0.0, na, nl);

  const auto kept = bm::pipeline::matchDescriptor(mixed, region, cfg);
  ASSERT_TRUE(kept.matched) << kept.message;
  EXPECT_NEAR(kept.coarse_across_mm, 0.0, 0.05);
  EXPECT_FALSE(kept.refined);
  EXPECT_DOUBLE_EQ(kept.across_mm, kept.coarse_across_mm);
  EXPECT_DOUBLE_EQ(kept.along_mm, kept.coarse_along_mm);

  DescriptorConfig wide = cfg;
  wide.refine_half_mm = 3.2;
  const auto moved = bm::pipeline::matchDescriptor(mixed, region, wide);
  ASSERT_TRUE(moved.matched);
  EXPECT_TRUE(moved.refined);
  EXPECT_NEAR(moved.across_mm, 2.0, 0.05);
  EXPECT_NEAR(moved.along_mm, 0.0, 0.05);
}

TEST(Descriptor, ARefinementFinerThanTwoSamplesACellIsRefused) {
  DescriptorConfig cfg;
  cfg.refine_grid = 17;  // 32 samples a side: fewer than 2 a cell
  EXPECT_NE(cfg.validate().find("descriptor.refine_grid"), std::string::npos) << cfg.validate();
  cfg.refine_grid = 16;
  EXPECT_EQ(cfg.validate(), "");
  cfg.refine_half_mm = std::nan("");
  EXPECT_NE(cfg.validate().find("descriptor.refine_half_mm"), std::string::npos);
  cfg.refine_half_mm = 13.0;  // beyond the patch's side, grid x cell_mm = 12 mm
  EXPECT_NE(cfg.validate().find("descriptor.refine_half_mm"), std::string::npos);
  // A D_2d without the fine D (made with the refinement off) is matched unrefined, as is any
  // with a search of no sample either side.
  DescriptorConfig off;
  off.refine_grid = 0;
  const auto v = bm::testing::renderObliqueView(kStartAcross, kStartAlong, ObliqueViewConfig{}, kTexture);
  const auto loc = bm::pipeline::locateByDescriptor(uvDescriptor(off), searchView(v), v.intensity,
                                                    planeCloud(v, {}), DescriptorConfig{});
  ASSERT_TRUE(loc.ok) << loc.message;
  EXPECT_FALSE(loc.match.refined);
  DescriptorConfig none;
  none.refine_half_mm = 0.0;
  const auto loc0 = bm::pipeline::locateByDescriptor(uvDescriptor(none), searchView(v), v.intensity,
                                                     planeCloud(v, {}), none);
  ASSERT_TRUE(loc0.ok) << loc0.message;
  EXPECT_FALSE(loc0.match.refined);
  EXPECT_DOUBLE_EQ(loc0.match.across_mm, loc.match.across_mm);
  EXPECT_DOUBLE_EQ(loc0.match.along_mm, loc.match.along_mm);
}

// The curve docs/figures.md quotes: P_sif error and the OpenCV SIFT baseline against rotation.
TEST(DescriptorAccuracy, ErrorVersusRotationCurve) {
  std::printf("| rotation (deg) | SIFT-like matched | its P_sif error (mm) | best-position error (mm) | "
              "distance | OpenCV SIFT matched | its best-position error (mm) | distance |\n");
  double worst_to_3 = 0;
  for (double deg : {0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0}) {
    double e_sum = 0, b_sum = 0, s_sum = 0, d_sum = 0, sd_sum = 0;
    int matched = 0, s_matched = 0;
    const int seeds = 4;
    for (int k = 0; k < seeds; ++k) {
      ObliqueViewConfig oc;
      oc.rotation_deg = (k % 2 ? -deg : deg);
      oc.seed = 31 + k;
      const Trial t = runTrial(oc);
      const Trial s = runSiftTrial(oc);
      if (t.matched) e_sum += t.error_mm;
      b_sum += t.best_error_mm;
      s_sum += s.best_error_mm;
      d_sum += t.distance;
      sd_sum += s.distance;
      matched += t.matched;
      s_matched += s.matched;
      if (deg <= 3.0) worst_to_3 = std::max(worst_to_3, t.error_mm);
    }
    std::printf("| %4.1f | %d/%d | %s | %.3f | %.3f | %d/%d | %.3f | %.3f |\n", deg, matched, seeds,
                matched ? std::to_string(e_sum / matched).substr(0, 5).c_str() : "-", b_sum / seeds,
                d_sum / seeds, s_matched, seeds, s_sum / seeds, sd_sum / seeds);
  }
  EXPECT_LE(worst_to_3, 0.5);
}

// A start 8.6 mm along from the window's centre, just beyond its 8 mm: the nearest the window
// holds is on its edge toward the start, and the match says so (fusion.along_from_descriptor
// does not take such a place along). 7 mm from the centre, inside the window, it does not.
// (Further beyond, the nearest lies anywhere in the window, mostly above h1.)
TEST(Descriptor, ANearestOnTheWindowsEdgeAlongIsFlagged) {
  DescriptorConfig cfg;
  cfg.h1 = 2.0;  // every nearest a match: the flag is what is tested
  const UvViewConfig uv;
  const Descriptor d2d = uvDescriptor(cfg, uv);
  const int na = bm::pipeline::searchSamplesAcross(cfg), nl = bm::pipeline::searchSamplesAlong(cfg);
  const int px = static_cast<int>(std::ceil(std::max(na, nl) * cfg.sample_mm / uv.mm_per_px)) + 80;
  const cv::Mat img = bm::testing::renderUvView(kStartAcross, kStartAlong, px, px, uv, kTexture);
  auto region = [&](double dl) {
    FaceToImage map;
    map.col0 = 0.5 * (px - 1);
    map.row0 = 0.5 * (px - 1) + dl / uv.mm_per_px;
    map.dcol_dacross = map.drow_dalong = 1.0 / uv.mm_per_px;
    return bm::pipeline::sampleImage(img, map, na, nl, cfg.sample_mm);
  };
  const auto inside = bm::pipeline::matchDescriptor(d2d, region(7.0), cfg);
  ASSERT_TRUE(inside.matched) << inside.message;
  EXPECT_NEAR(inside.along_mm, -7.0, 0.1);
  EXPECT_FALSE(inside.on_window_edge_along);
  const auto beyond = bm::pipeline::matchDescriptor(d2d, region(8.6), cfg);
  ASSERT_TRUE(beyond.matched) << beyond.message;
  EXPECT_TRUE(beyond.on_window_edge_along) << "nearest at " << beyond.coarse_along_mm << " mm";
  EXPECT_LE(beyond.coarse_along_mm, -cfg.search_half_along_mm + cfg.sample_mm);
}
