// The 2D MT cameras: flaws where the geometry says and as bright as their contrast, the false
// indications and sensor effects one switch at a time, Mono16, determinism.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "render/renderer.hpp"
#include "render_test_support.hpp"

namespace billetmark::render {
namespace {

Renderer& renderer() {
  static Renderer r;
  return r;
}

/// No noise, uniform UV, no vignetting, no texture, no clutter, no variation along the flaws:
/// what is left is the flaws' profiles on a flat background.
MtCameraConfig cleanCamera(sim::BilletFace face) {
  MtCameraConfig c = defaultMtCamera(face, testing::sampleLine());
  c.shot_noise_enabled = false;
  c.read_noise_enabled = false;
  c.uv_nonuniformity_enabled = false;
  c.vignetting_enabled = false;
  return c;
}

SceneState cleanScene() {
  SceneState s = testing::lineScene();
  BilletInstance& b = s.billets[0];
  b.mt.corner_glow_enabled = false;
  b.mt.scratches_enabled = false;
  b.mt.clumps_enabled = false;
  b.mt.specks_enabled = false;
  b.mt.flaw_brightness_variation = 0.0;
  b.mt.flaw_width_variation = 0.0;
  s.appearance.mill_scale_contrast = 0.0;
  s.appearance.grinding_contrast = 0.0;
  s.appearance.grain_contrast = 0.0;
  s.appearance.uv_texture_gain = 0.0;
  return s;
}

/// u of the truth polyline at row v (linear interpolation), NaN if the row is not covered.
double truthColumnAt(const std::vector<Eigen::Vector2d>& pl, double v) {
  for (std::size_t k = 0; k + 1 < pl.size(); ++k) {
    const double v0 = pl[k].y();
    const double v1 = pl[k + 1].y();
    if ((v - v0) * (v - v1) <= 0.0 && v0 != v1) {
      const double t = (v - v0) / (v1 - v0);
      return pl[k].x() + t * (pl[k + 1].x() - pl[k].x());
    }
  }
  return std::nan("");
}

const FlawTruthPx* findFlaw(const MtImage& img, int id) {
  for (const FlawTruthPx& f : img.flaws) {
    if (f.flaw_id == id) return &f;
  }
  return nullptr;
}

TEST(MtGeometry, TruthFollowsTheCameraModel) {
  // A point on face A's centre line at the station row projects to the principal point column
  // (the optical axis goes through it); checked with the model written out here.
  const MtCameraConfig c = cleanCamera(sim::BilletFace::kA);
  const LineLayout line = testing::sampleLine();
  sim::BilletGeometry g;
  const Eigen::Isometry3d T_wb = nominalBilletPose(line, 10.3);
  for (const double across : {0.030, 0.055, 0.070, 0.110}) {
    const Eigen::Vector3d pw = T_wb * sim::facePointStraight(g, sim::BilletFace::kA, across, 10.3 - line.mt_station_y_m);
    const Eigen::Vector3d pc = c.T_world_camera.inverse() * pw;
    const double x = pc.x() / pc.z();
    const double y = pc.y() / pc.z();
    const double r2 = x * x + y * y;
    const double f = 1.0 + c.k1 * r2 + c.k2 * r2 * r2;
    Eigen::Vector2d px;
    ASSERT_TRUE(projectMt(c, pc, px));
    EXPECT_NEAR(px.x(), c.intrinsics.fx_px * f * x + c.intrinsics.cx_px, 1e-9);
    EXPECT_NEAR(px.y(), c.intrinsics.cy_px, 1e-6);  // the station row is the optical axis' row
    // Columns grow with across_m; 0.0938 mm per pixel near the axis.
    EXPECT_NEAR(px.x() - c.intrinsics.cx_px, (across - 0.070) / 0.0938e-3, 0.03 * std::abs(across - 0.070) / 0.0938e-3 + 1.0);
  }
}

TEST(MtGeometry, FlawAppearsWhereTheGeometrySaysAtItsContrast) {
  const SceneState s = cleanScene();
  for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
    const MtCameraConfig c = cleanCamera(face);
    const MtImage img = renderer().render(s, c, 4);
    ASSERT_EQ(img.error, "");
    const double full = 0.6 * 255.0;  // a contrast-1 flaw, DN above the black level
    for (const sim::FlawLine& fl : s.billets[0].flaws) {
      const FlawTruthPx* f = findFlaw(img, fl.id);
      if (fl.face != face) {
        EXPECT_EQ(f, nullptr) << "flaw " << fl.id << " is on the other face";
        continue;
      }
      if (std::abs(fl.start_m - 10.3) > 0.5) continue;  // not at the MT station
      ASSERT_NE(f, nullptr) << "flaw " << fl.id;
      SCOPED_TRACE("flaw " + std::to_string(fl.id));
      int rows = 0;
      std::vector<double> peaks;
      for (int v = 10; v < img.height - 10; v += 7) {
        const double u_truth = truthColumnAt(f->centre_px, v);
        if (std::isnan(u_truth)) continue;
        // Dashes: only rows well inside a lit dash.
        bool lit = fl.dash_period_m == 0.0;
        for (const auto& d : f->lit_px) {
          if (d.size() >= 2 && v > d.front().y() + 3 && v < d.back().y() - 3) lit = true;
        }
        if (!lit) continue;
        const int uc = static_cast<int>(std::lround(u_truth));
        const double bg = img.at(uc - 60, v);
        double sw = 0.0;
        double su = 0.0;
        double peak = 0.0;
        for (int u = uc - 40; u <= uc + 40; ++u) {
          const double w = std::max(0.0, img.at(u, v) - bg);
          sw += w;
          su += w * u;
          peak = std::max(peak, w);
        }
        ASSERT_GT(sw, 0.0);
        EXPECT_NEAR(su / sw, u_truth, 1.0) << "row " << v;
        peaks.push_back(peak);
        ++rows;
      }
      ASSERT_GT(rows, 5);
      std::nth_element(peaks.begin(), peaks.begin() + peaks.size() / 2, peaks.end());
      EXPECT_NEAR(peaks[peaks.size() / 2], fl.contrast * full, 0.06 * fl.contrast * full + 2.0);
    }
  }
}

TEST(MtGeometry, DashesAreLitWhereTheTruthSays) {
  const SceneState s = cleanScene();
  const MtImage img = renderer().render(s, cleanCamera(sim::BilletFace::kA), 4);
  ASSERT_EQ(img.error, "");
  const FlawTruthPx* f = findFlaw(img, 2);  // 50 mm, 12 mm period, 60 % duty
  ASSERT_NE(f, nullptr);
  EXPECT_GE(f->lit_px.size(), 4u);
  EXPECT_LE(f->lit_px.size(), 5u);
  // Between two dashes the line is dark.
  const auto& d0 = f->lit_px[0];
  const auto& d1 = f->lit_px[1];
  const double gap_v = 0.5 * (d0.back().y() + d1.front().y());
  const int gap_u = static_cast<int>(std::lround(truthColumnAt(f->centre_px, gap_v)));
  EXPECT_LT(img.at(gap_u, static_cast<int>(gap_v)), img.at(gap_u - 60, static_cast<int>(gap_v)) + 3);
}

// ---- one switch at a time ---------------------------------------------------------------------

double distanceToSegment(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  const double t = d.squaredNorm() > 0.0 ? std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
  return (p - (a + t * d)).norm();
}

/// Pixels that differ between two images.
std::vector<Eigen::Vector2d> changedPixels(const MtImage& a, const MtImage& b) {
  std::vector<Eigen::Vector2d> out;
  for (int v = 0; v < a.height; ++v) {
    for (int u = 0; u < a.width; ++u) {
      if (a.at(u, v) != b.at(u, v)) out.emplace_back(u, v);
    }
  }
  return out;
}

TEST(MtEffects, EachFalseIndicationSwitchChangesOnlyItsIndications) {
  const SceneState s = testing::lineScene();
  const MtCameraConfig c = defaultMtCamera(sim::BilletFace::kB, testing::sampleLine());
  const MtImage base = renderer().render(s, c, 9);
  ASSERT_EQ(base.error, "");
  const double px_per_m = 1.0 / 0.0938e-3;
  struct Case {
    const char* name;
    bool MtSurface::*flag;
    IndicationKind kind;
  };
  const Case cases[] = {{"scratches", &MtSurface::scratches_enabled, IndicationKind::kScratch},
                        {"clumps", &MtSurface::clumps_enabled, IndicationKind::kClump},
                        {"specks", &MtSurface::specks_enabled, IndicationKind::kSpeck}};
  for (const Case& k : cases) {
    SCOPED_TRACE(k.name);
    std::vector<const IndicationTruthPx*> mine;
    for (const IndicationTruthPx& t : base.indications) {
      if (t.kind == k.kind) mine.push_back(&t);
    }
    ASSERT_FALSE(mine.empty()) << "the frame should show some";
    SceneState off = s;
    off.billets[0].mt.*(k.flag) = false;
    const MtImage other = renderer().render(off, c, 9);
    ASSERT_EQ(other.error, "");
    int outside = 0;
    const std::vector<Eigen::Vector2d> changed = changedPixels(base, other);
    EXPECT_FALSE(changed.empty());
    for (const Eigen::Vector2d& p : changed) {
      bool near = false;
      for (const IndicationTruthPx* t : mine) {
        const double reach = (k.kind == IndicationKind::kScratch ? 1.5e-3 : 0.75 * t->size_m + 1.0e-3) * px_per_m;
        const double d = t->polyline_px.size() == 2 ? distanceToSegment(p, t->polyline_px[0], t->polyline_px[1])
                                                     : (p - t->centre_px).norm();
        if (d <= reach) near = true;
      }
      // Items whose centre lies just outside the frame reach into it: only at the border.
      const bool border = p.x() < 60 || p.y() < 60 || p.x() > base.width - 60 || p.y() > base.height - 60;
      if (!near && !border) ++outside;
    }
    EXPECT_EQ(outside, 0);
    // The other kinds are untouched: their truth is the same.
    for (const IndicationTruthPx& t : other.indications) EXPECT_NE(t.kind, k.kind);
  }
}

/// The frame of scene `s` with the corner glow and without it (seed 9).
std::pair<MtImage, MtImage> withAndWithoutGlow(const SceneState& s, const MtCameraConfig& c) {
  SceneState off = s;
  off.billets[0].mt.corner_glow_enabled = false;
  return {renderer().render(s, c, 9), renderer().render(off, c, 9)};
}

TEST(MtEffects, CornerGlowSwitchChangesOnlyTheFaceEdges) {
  const SceneState s = testing::lineScene();
  const MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA, testing::sampleLine());
  const auto [base, other] = withAndWithoutGlow(s, c);
  ASSERT_EQ(base.error, "");
  ASSERT_EQ(other.error, "");
  // The face's edges (across 0 and 140 mm) are about 746 px either side of the principal point.
  const double half_face_px = 0.070 / 0.0938e-3;
  const std::vector<Eigen::Vector2d> changed = changedPixels(base, other);
  ASSERT_GT(changed.size(), 10000u);
  for (const Eigen::Vector2d& p : changed) {
    const double from_edge = std::abs(std::abs(p.x() - c.intrinsics.cx_px) - half_face_px);
    ASSERT_LT(from_edge, 0.012 / 0.0938e-3) << p.transpose();
  }
  // And the glow is bright: well above the steel beside it.
  const int v = base.height / 2;
  const int u_edge = static_cast<int>(c.intrinsics.cx_px + half_face_px) - 20;
  EXPECT_GT(base.at(u_edge, v), other.at(u_edge, v) + 15);
}

// Both corners bounding each face glow, the ridge too, on a sharp-cornered billet as on the
// nominal one. Before, a sharp ridge was looked at from one face only, so camera A or B saw it
// turned away and drew no glow there: the detector lost that edge and read x_2d 1.2 mm off near it.
TEST(MtEffects, BothEdgesOfEachFaceGlowOnSharpAndRoundedCorners) {
  for (const double r : {0.0, 0.004}) {
    for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
      SCOPED_TRACE(std::string("corner radius ") + std::to_string(r * 1e3) + " mm, face " + sim::toString(face));
      SceneState s = testing::lineScene();
      s.billets[0].geometry.corner_radius_m = r;
      const MtCameraConfig c = defaultMtCamera(face, testing::sampleLine());
      const auto [base, other] = withAndWithoutGlow(s, c);
      ASSERT_EQ(base.error, "");
      ASSERT_EQ(other.error, "");
      const double half_face_px = 0.070 / 0.0938e-3;
      const int v = base.height / 2;
      for (const int side : {-1, 1}) {
        int brightest = 0;
        for (int k = -40; k <= 5; ++k) {
          const int u = static_cast<int>(c.intrinsics.cx_px + side * (half_face_px + k));
          if (u < 0 || u >= base.width) continue;
          brightest = std::max(brightest, static_cast<int>(base.at(u, v)) - static_cast<int>(other.at(u, v)));
        }
        EXPECT_GT(brightest, 15) << "side " << side;
      }
    }
  }
}

TEST(MtEffects, SensorSwitches) {
  const SceneState s = cleanScene();
  MtCameraConfig c = cleanCamera(sim::BilletFace::kA);
  const MtImage flat = renderer().render(s, c, 2);
  ASSERT_EQ(flat.error, "");
  auto patchMean = [](const MtImage& img, int u0, int v0) {
    double sum = 0.0;
    for (int v = v0; v < v0 + 40; ++v) {
      for (int u = u0; u < u0 + 40; ++u) sum += img.at(u, v);
    }
    return sum / 1600.0;
  };
  const int cu = static_cast<int>(c.intrinsics.cx_px) - 300;  // on the face, off the flaws
  const int cv = static_cast<int>(c.intrinsics.cy_px) - 20;
  // Vignetting: darker towards the corners, the centre untouched.
  MtCameraConfig vig = c;
  vig.vignetting_enabled = true;
  const MtImage with_vig = renderer().render(s, vig, 2);
  EXPECT_NEAR(patchMean(with_vig, cu + 280, cv), patchMean(flat, cu + 280, cv), 1.0);
  EXPECT_LT(patchMean(with_vig, cu - 300, 20), patchMean(flat, cu - 300, 20) - 0.8);
  // Shot and read noise: same mean, more spread.
  MtCameraConfig noisy = c;
  noisy.shot_noise_enabled = true;
  noisy.read_noise_enabled = true;
  noisy.gain_db = 12.0;
  MtCameraConfig quiet = c;
  quiet.gain_db = 12.0;
  const MtImage a = renderer().render(s, noisy, 2);
  const MtImage b = renderer().render(s, quiet, 2);
  double sum_d = 0.0;
  double sum_d2 = 0.0;
  int n = 0;
  for (int v = cv; v < cv + 100; ++v) {
    for (int u = cu; u < cu + 100; ++u) {
      const double d = a.at(u, v) - b.at(u, v);
      sum_d += d;
      sum_d2 += d * d;
      ++n;
    }
  }
  const double mean = sum_d / n;
  const double sd = std::sqrt(sum_d2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.3);
  // Background 0.08 * 19200 e- = 1536 e-: shot noise 39 e-, read noise 6.5 e-, K = 255/32000 * 4:
  // about 1.27 DN (plus the quantization of both images).
  EXPECT_NEAR(sd, 1.27, 0.3);
  // UV non-uniformity: the two lamps beside the camera light the middle of the face best; 60 mm
  // across from it the irradiance is a few percent lower, and never below 60 %.
  MtCameraConfig uv = quiet;
  uv.uv_nonuniformity_enabled = true;
  const MtImage lit = renderer().render(s, uv, 2);
  const MtImage unlit = renderer().render(s, quiet, 2);
  const double centre = patchMean(lit, cu + 280, cv);
  const double side = patchMean(lit, cu - 300, cv);
  EXPECT_NEAR(centre, patchMean(unlit, cu + 280, cv), 1.0);
  EXPECT_GT(centre - side, 1.0);
  EXPECT_GT(side, 0.6 * centre);
}

TEST(MtFormat, Mono16CarriesTheBitDepth) {
  const SceneState s = cleanScene();
  MtCameraConfig c = cleanCamera(sim::BilletFace::kA);
  c.format = PixelFormat::kMono16;
  c.bit_depth = 12;
  c.black_level_dn = 32.0;
  const MtImage img = renderer().render(s, c, 1);
  ASSERT_EQ(img.error, "");
  EXPECT_TRUE(img.mono8.empty());
  ASSERT_EQ(img.mono16.size(), static_cast<std::size_t>(img.width) * img.height);
  EXPECT_EQ(img.bit_depth, 12);
  const int maxv = *std::max_element(img.mono16.begin(), img.mono16.end());
  EXPECT_LE(maxv, 4095);
  const FlawTruthPx* f = findFlaw(img, 1);
  ASSERT_NE(f, nullptr);
  const Eigen::Vector2d mid = f->centre_px[f->centre_px.size() / 2];
  int peak = 0;
  for (int du = -10; du <= 10; ++du) {
    peak = std::max(peak, img.at(static_cast<int>(std::lround(mid.x())) + du, static_cast<int>(mid.y())));
  }
  EXPECT_NEAR(peak - img.at(static_cast<int>(mid.x()) - 60, static_cast<int>(mid.y())), 0.6 * 4095, 0.06 * 0.6 * 4095);
}

TEST(MtDeterminism, SameSeedSameBits) {
  const SceneState s = testing::lineScene();
  const MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA, testing::sampleLine());
  const MtImage a = renderer().render(s, c, 31);
  Renderer fresh;
  const MtImage b = fresh.render(s, c, 31);
  ASSERT_EQ(a.error, "");
  EXPECT_EQ(a.mono8, b.mono8);
  ASSERT_EQ(a.flaws.size(), b.flaws.size());
  ASSERT_EQ(a.indications.size(), b.indications.size());
  for (std::size_t k = 0; k < a.flaws.size(); ++k) EXPECT_EQ(a.flaws[k].centre_px, b.flaws[k].centre_px);
  const MtImage c2 = renderer().render(s, c, 32);
  EXPECT_NE(a.mono8, c2.mono8);
  EXPECT_EQ(a.indications.size(), c2.indications.size());  // the clutter is on the billet
}

TEST(MtDeterminism, ClutterStaysOnTheBilletAsItMoves) {
  // 30 mm of travel later the same speck is 30 mm further along the image (rows grow with the
  // distance behind the head, so it moves up by 30 mm / 0.0938 mm).
  const SceneState s = testing::lineScene();
  SceneState moved = s;
  moved.billets[0].T_world_billet.translation().y() += 0.03;
  const MtCameraConfig c = defaultMtCamera(sim::BilletFace::kB, testing::sampleLine());
  const MtImage a = renderer().render(s, c, 1);
  const MtImage b = renderer().render(moved, c, 1);
  int matched = 0;
  for (const IndicationTruthPx& ta : a.indications) {
    for (const IndicationTruthPx& tb : b.indications) {
      if (ta.kind == tb.kind && (ta.surface_m - tb.surface_m).norm() < 1e-12) {
        EXPECT_NEAR(tb.centre_px.y() - ta.centre_px.y(), -0.03 / 0.0938e-3, 8.0);
        EXPECT_NEAR(tb.centre_px.x(), ta.centre_px.x(), 3.0);
        ++matched;
      }
    }
  }
  EXPECT_GT(matched, 3);
}

}  // namespace
}  // namespace billetmark::render
