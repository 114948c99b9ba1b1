// The section at the detection station from both MT cameras' corner glow, and x_2d under
// perspective (pipeline/mt_section.hpp): the forward model against a pinhole worked by hand, the
// solve's round trip, and refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "pipeline/mt_section.hpp"

namespace bm = billetmark;
using bm::pipeline::Face;
using bm::pipeline::MtSectionGeometry;
using bm::pipeline::MtSectionPose;

namespace {

MtSectionGeometry defaultGeometry() {
  MtSectionGeometry g;  // 140 mm faces, 400 mm standoff, 0.0938 mm per pixel, axis at 967.5
  g.a.axis_px = g.b.axis_px = 967.5;
  g.a.mm_per_px = g.b.mm_per_px = 0.0938;
  g.glow_inset_mm = 2.2;
  return g;
}

MtSectionPose pose(double roll_deg, double dx_mm, double dz_mm) {
  MtSectionPose p;
  p.roll_rad = roll_deg * M_PI / 180.0;
  p.dx_mm = dx_mm;
  p.dz_mm = dz_mm;
  return p;
}

}  // namespace

TEST(MtSection, TheNominalSectionShowsItsGlowWhereTheLinearMappingPutsIt) {
  const MtSectionGeometry g = defaultGeometry();
  for (Face f : {Face::kA, Face::kB}) {
    double lo = 0, hi = 0;
    bm::pipeline::mtGlowColumns(g, f, pose(0, 0, 0), lo, hi);
    EXPECT_NEAR(lo, 967.5 - (70.0 - 2.2) / 0.0938, 1e-9);
    EXPECT_NEAR(hi, 967.5 + (70.0 - 2.2) / 0.0938, 1e-9);
    for (double col : {300.0, 967.5, 1500.0})
      EXPECT_NEAR(bm::pipeline::perspectiveX2dCorrection(g, f, pose(0, 0, 0), col), 0.0, 1e-9);
  }
}

// A section shifted 10 mm toward face B's camera and nothing else: B's face comes nearer by
// 10 / sqrt 2 mm along its normal, so its glow spreads by the pinhole's 400 / (400 - 7.07).
TEST(MtSection, AFaceNearerItsCameraLooksWider) {
  const MtSectionGeometry g = defaultGeometry();
  double lo = 0, hi = 0;
  bm::pipeline::mtGlowColumns(g, Face::kB, pose(0, -10.0, 0), lo, hi);
  const double z = 400.0 - 10.0 / std::sqrt(2.0);
  const double shift = -10.0 / std::sqrt(2.0);  // along B's x_2d direction (1, 1) / sqrt 2
  EXPECT_NEAR(lo, 967.5 + (shift - 67.8) / z * 400.0 / 0.0938, 1e-6);
  EXPECT_NEAR(hi, 967.5 + (shift + 67.8) / z * 400.0 / 0.0938, 1e-6);
}

TEST(MtSection, TheSolveReturnsThePoseAndTheGlowsInsetThatMadeTheColumns) {
  MtSectionGeometry g = defaultGeometry();
  for (const MtSectionPose truth : {pose(6.0, -12.0, 7.0), pose(-9.5, 3.0, -2.0), pose(0.3, 0.5, 0.2)}) {
    double a_lo, a_hi, b_lo, b_hi;
    bm::pipeline::mtGlowColumns(g, Face::kA, truth, a_lo, a_hi);
    bm::pipeline::mtGlowColumns(g, Face::kB, truth, b_lo, b_hi);
    MtSectionGeometry start = g;
    start.glow_inset_mm = 1.2;  // the solve finds the inset itself
    const MtSectionPose p = bm::pipeline::solveMtSection(start, a_lo, a_hi, b_lo, b_hi);
    ASSERT_TRUE(p.ok) << p.message;
    EXPECT_NEAR(p.roll_rad, truth.roll_rad, 1e-7);
    EXPECT_NEAR(p.dx_mm, truth.dx_mm, 1e-4);
    EXPECT_NEAR(p.dz_mm, truth.dz_mm, 1e-4);
    EXPECT_NEAR(p.glow_inset_mm, 2.2, 1e-4);
    EXPECT_LT(p.rms_px, 1e-4);
  }
}

// The flaw's true place on a rolled face against what the linear mapping reads from its column:
// the correction closes the gap to the micrometre, and the gap itself is the ~1 mm the pinhole
// makes of a face tilted by 6 degrees at 400 mm.
TEST(MtSection, TheCorrectionTakesTheColumnToTheFlawsPlaceOnTheFace) {
  MtSectionGeometry g = defaultGeometry();
  const MtSectionPose p = [&] {
    MtSectionPose q = pose(6.0, -12.0, 7.0);
    q.glow_inset_mm = g.glow_inset_mm;
    return q;
  }();
  double worst_linear = 0.0;
  for (Face f : {Face::kA, Face::kB}) {
    double lo, hi;
    bm::pipeline::mtGlowColumns(g, f, p, lo, hi);
    for (double x2d : {15.0, 40.0, 70.0, 100.0, 125.0}) {
      // The face point's column, by the forward model (a glow line placed at that x_2d).
      MtSectionGeometry at = g;
      at.glow_inset_mm = 70.0 - std::abs(x2d - 70.0);
      double c_lo, c_hi;
      bm::pipeline::mtGlowColumns(at, f, p, c_lo, c_hi);
      const double column = x2d == 70.0 ? 0.5 * (c_lo + c_hi) : (x2d < 70.0 ? c_lo : c_hi);
      const double linear = 70.0 + (column - 0.5 * (lo + hi)) * g.a.mm_per_px;
      const double corrected = linear + bm::pipeline::perspectiveX2dCorrection(g, f, p, column);
      EXPECT_NEAR(corrected, x2d, 1e-6) << "face " << (f == Face::kA ? "A" : "B") << " x2d " << x2d;
      worst_linear = std::max(worst_linear, std::abs(linear - x2d));
    }
  }
  EXPECT_GT(worst_linear, 0.5);
}

TEST(MtSection, ColumnsThatNoSectionMakesAreRefused) {
  const MtSectionGeometry g = defaultGeometry();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bm::pipeline::solveMtSection(g, nan, 1600, 300, 1600).ok);
  // Face A's glow 60 mm apart, face B's 130: no square section shows both.
  const MtSectionPose p = bm::pipeline::solveMtSection(g, 967.5 - 320, 967.5 + 320, 233, 1702);
  EXPECT_FALSE(p.ok);
  EXPECT_FALSE(p.message.empty());
  MtSectionGeometry bad = g;
  bad.standoff_mm = 100;  // nearer than the face is wide
  const MtSectionPose q = bm::pipeline::solveMtSection(bad, 233, 1702, 233, 1702);
  EXPECT_FALSE(q.ok);
  EXPECT_NE(q.message.find("standoff_mm"), std::string::npos) << q.message;
}
