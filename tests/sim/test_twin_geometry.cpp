// The billet's exact surface (billet_surface.hpp): mass properties, signed distance, section
// maps and the ray cast the chalk uses, against deformBilletPoint and facePointStraight.
#include <gtest/gtest.h>

#include <cmath>

#include "sim/billet_surface.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

TEST(BilletSurface, MassPropertiesMatchANumericalIntegral) {
  BilletGeometry g;
  g.corner_radius_m = 0.012;
  g.length_m = 13.0;
  const BilletMassProperties m = billetMassProperties(g);
  // Grid integration of the rounded section (area, second moment) via the signed distance.
  const int n = 1401;  // odd: no cell centre falls on a 45 degree edge
  const double half = 0.5 * g.width_m * std::sqrt(2.0);  // the diamond's half diagonal
  const double cell = 2.0 * half / n;
  double area = 0.0, ixx = 0.0;
  const double cz = centreAxisOffset(g).z();
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k) {
      const double x = -half + (i + 0.5) * cell, z = -half + (k + 0.5) * cell;
      if (sectionSignedDistance(g, Eigen::Vector3d(x, 0.0, cz + z)) <= 0.0) {
        area += cell * cell;
        ixx += z * z * cell * cell;
      }
    }
  EXPECT_NEAR(m.section_area_m2, area, 2e-4 * area);
  EXPECT_NEAR(m.section_area_m2, g.width_m * g.width_m - (4.0 - kPi) * g.corner_radius_m * g.corner_radius_m, 1e-12);
  const double rho_len = g.density_kg_m3 * g.length_m;
  EXPECT_NEAR(m.inertia_kg_m2.y(), rho_len * 2.0 * ixx, 1e-3 * m.inertia_kg_m2.y());
  EXPECT_NEAR(m.inertia_kg_m2.x(), rho_len * ixx + m.mass_kg * g.length_m * g.length_m / 12.0, 1e-6 * m.inertia_kg_m2.x());
  EXPECT_NEAR(m.mass_kg, 7850.0 * m.section_area_m2 * 13.0, 1e-9);
  EXPECT_NEAR(m.centroid_in_b.z(), -g.width_m / std::sqrt(2.0), 1e-15);
  EXPECT_NEAR(m.centroid_in_b.y(), -6.5, 1e-15);
  // Sharp corners: the textbook square.
  g.corner_radius_m = 0.0;
  const BilletMassProperties sharp = billetMassProperties(g);
  EXPECT_NEAR(sharp.inertia_kg_m2.y(), sharp.mass_kg * g.width_m * g.width_m / 6.0, 1e-9 * sharp.inertia_kg_m2.y());
}

TEST(BilletSurface, SignedDistanceOfFacesCornersAndInside) {
  BilletGeometry g;
  g.corner_radius_m = 0.01;
  for (BilletFace f : {BilletFace::kA, BilletFace::kB}) {
    const Eigen::Vector3d p = facePointStraight(g, f, 0.05, 1.0);
    Eigen::Vector3d n;
    EXPECT_NEAR(sectionSignedDistance(g, p, &n), 0.0, 1e-12);
    EXPECT_NEAR((n - faceNormalStraight(f)).norm(), 0.0, 1e-12);
    EXPECT_NEAR(sectionSignedDistance(g, p + 0.003 * faceNormalStraight(f)), 0.003, 1e-12);
    EXPECT_NEAR(sectionSignedDistance(g, p - 0.002 * faceNormalStraight(f)), -0.002, 1e-12);
  }
  // The sharp ridge is outside the rounded one by r (sqrt 2 - 1).
  EXPECT_NEAR(sectionSignedDistance(g, Eigen::Vector3d::Zero()), g.corner_radius_m * (std::sqrt(2.0) - 1.0), 1e-12);
  // The centre is L / 2 inside.
  EXPECT_NEAR(sectionSignedDistance(g, centreAxisOffset(g)), -0.5 * g.width_m, 1e-12);
}

TEST(BilletSurface, SectionMapIsDeformBilletPointAndInverts) {
  BilletGeometry g;
  g.bow_m = 0.01;
  g.twist_rad_per_m = 0.01;
  for (double along : {0.0, 1.3, 7.0, 13.9}) {
    const SectionMap map = sectionMap(g, along);
    for (BilletFace f : {BilletFace::kA, BilletFace::kB}) {
      const Eigen::Vector3d p = facePointStraight(g, f, 0.03, along);
      EXPECT_NEAR((map.toDeformed(p) - deformBilletPoint(g, p)).norm(), 0.0, 1e-14);
      EXPECT_NEAR((map.toStraight(map.toDeformed(p)) - p).norm(), 0.0, 1e-14);
    }
  }
}

TEST(BilletSurface, RayCastFindsTheDeformedFacePoint) {
  BilletGeometry g;
  g.bow_m = 0.008;
  g.twist_rad_per_m = 0.004;
  for (BilletFace f : {BilletFace::kA, BilletFace::kB})
    for (double across : {0.02, 0.07, 0.12})
      for (double along : {0.5, 6.0, 13.0}) {
        const Eigen::Vector3d target = deformBilletPoint(g, facePointStraight(g, f, across, along));
        // Straight down from 0.3 m above, slightly off vertical as a real tool axis is.
        const Eigen::Vector3d dir = Eigen::Vector3d(0.01, 0.02, -1.0).normalized();
        const Eigen::Vector3d origin = target - 0.3 * dir;
        const auto hit = raycastBillet(g, origin, dir);
        ASSERT_TRUE(hit.has_value()) << across << " " << along;
        EXPECT_FALSE(hit->origin_inside);
        EXPECT_NEAR((hit->point_b - target).norm(), 0.0, 1e-7) << across << " " << along;
        EXPECT_NEAR(hit->t, 0.3, 1e-7);
        EXPECT_NEAR(hit->along_m, along, 1e-6);
        EXPECT_GT(hit->normal_b.z(), 0.6);  // an upper face
      }
}

TEST(BilletSurface, RayCastRoundedCornerMissesAndInside) {
  BilletGeometry g;
  g.corner_radius_m = 0.01;
  const double cz = centreAxisOffset(g).z();
  // Straight down through the ridge: the rounded ridge is r (sqrt 2 - 1) below the sharp one.
  auto hit = raycastBillet(g, Eigen::Vector3d(0.0, -1.0, 0.5), -Eigen::Vector3d::UnitZ());
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->point_b.z(), -g.corner_radius_m * (std::sqrt(2.0) - 1.0), 1e-12);
  EXPECT_NEAR(hit->normal_b.z(), 1.0, 1e-12);
  // Beside the billet, beyond the side corner: nothing.
  EXPECT_FALSE(raycastBillet(g, Eigen::Vector3d(0.2, -1.0, 0.5), -Eigen::Vector3d::UnitZ()));
  // Past the head or the tail: nothing.
  EXPECT_FALSE(raycastBillet(g, Eigen::Vector3d(0.01, 0.1, 0.5), -Eigen::Vector3d::UnitZ()));
  EXPECT_FALSE(raycastBillet(g, Eigen::Vector3d(0.01, -14.1, 0.5), -Eigen::Vector3d::UnitZ()));
  // From inside.
  hit = raycastBillet(g, Eigen::Vector3d(0.0, -1.0, cz), -Eigen::Vector3d::UnitZ());
  ASSERT_TRUE(hit);
  EXPECT_TRUE(hit->origin_inside);
  // Grazing the side corner's arc from above: hits at the arc, normal along the arc's radius.
  const double side_x = g.width_m / std::sqrt(2.0) - g.corner_radius_m * (std::sqrt(2.0) - 1.0);
  hit = raycastBillet(g, Eigen::Vector3d(side_x - 1e-4, -1.0, 0.5), -Eigen::Vector3d::UnitZ());
  ASSERT_TRUE(hit);
  EXPECT_NEAR(sectionSignedDistance(g, hit->point_b), 0.0, 1e-12);
  EXPECT_GT(hit->normal_b.x(), 0.9);
}

}  // namespace
}  // namespace billetmark::sim
