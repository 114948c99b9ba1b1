// Eq. 6: every branch, the threshold's edge, and bad input.
#include <gtest/gtest.h>

#include <cmath>

#include <Eigen/Geometry>

#include "pipeline/fusion.hpp"

using billetmark::pipeline::FusionBranch;
using billetmark::pipeline::FusionConfig;
using billetmark::pipeline::fuse;

namespace {
const Eigen::Vector3d kProj(0.010, 0.0, 0.600);
}

TEST(Fusion, TakesTheDescriptorPointWhenItAgreesWithinH2) {
  const Eigen::Vector3d sif = kProj + Eigen::Vector3d(0.002, 0.001, 0.0);
  const auto r = fuse(kProj, sif, FusionConfig{0.004});
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.branch, FusionBranch::kDescriptor);
  EXPECT_EQ(r.point_cam_m, sif);
  EXPECT_NEAR(r.separation_m, std::sqrt(5.0) * 1e-3, 1e-12);
  ASSERT_TRUE(r.p_proj && r.p_sif);
}

TEST(Fusion, TakesTheProjectionWhenTheyDisagree) {
  const Eigen::Vector3d sif = kProj + Eigen::Vector3d(0.0, 0.0045, 0.0);
  const auto r = fuse(kProj, sif, FusionConfig{0.004});
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.branch, FusionBranch::kProjectionDisagree);
  EXPECT_EQ(r.point_cam_m, kProj);
  EXPECT_EQ(*r.p_sif, sif);  // both candidates are returned
}

TEST(Fusion, ThresholdIsInclusiveAsEq6Writes) {
  const Eigen::Vector3d sif = kProj + Eigen::Vector3d(0.004, 0.0, 0.0);
  EXPECT_EQ(fuse(kProj, sif, FusionConfig{0.004 + 1e-12}).branch, FusionBranch::kDescriptor);
  EXPECT_EQ(fuse(kProj, sif, FusionConfig{0.004 - 1e-9}).branch, FusionBranch::kProjectionDisagree);
}

TEST(Fusion, FallsBackToProjectionWithoutADescriptorMatch) {
  const auto r = fuse(kProj, std::nullopt);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.branch, FusionBranch::kProjectionNoMatch);
  EXPECT_EQ(r.point_cam_m, kProj);
  const auto nan = fuse(kProj, Eigen::Vector3d(NAN, 0, 0));
  EXPECT_EQ(nan.branch, FusionBranch::kProjectionNoMatch);
}

TEST(Fusion, NoProjectionMeansNoPoint) {
  const auto r = fuse(std::nullopt, kProj);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.branch, FusionBranch::kNone);
  EXPECT_FALSE(r.message.empty());
}

TEST(Fusion, InvalidThresholdIsRefused) {
  const auto r = fuse(kProj, kProj, FusionConfig{-1.0});
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("h2"), std::string::npos);
}

// fusion.along_from_descriptor: P_proj lies where the encoders put the start along the billet,
// so a P_sif 20 mm along and 0.3 mm across of it agrees with it across the billet. Eq. 6 as
// written refuses it (20 mm > h2); across the billet only, it is taken with its place along.
// The billet's axis here is tilted in the camera frame, as a yawed billet's is.
TEST(Fusion, AlongTheBilletTheDescriptorsPointIsTakenWhenTheySayAcrossOnly) {
  const Eigen::Vector3d axis = Eigen::Vector3d(0.05, -1.0, 0.02).normalized();
  Eigen::Vector3d across = axis.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d sif = kProj + 0.020 * axis + 0.0003 * across;

  const auto paper = fuse(kProj, sif, FusionConfig{0.001}, axis);
  ASSERT_TRUE(paper.ok);
  EXPECT_EQ(paper.branch, FusionBranch::kProjectionDisagree);
  EXPECT_EQ(paper.point_cam_m, kProj);
  EXPECT_NEAR(paper.sif_along_m, 0.020, 1e-12) << "measured with the setting off too";

  FusionConfig along{0.001};
  along.along_from_descriptor = true;
  const auto r = fuse(kProj, sif, along, axis);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.branch, FusionBranch::kDescriptor);
  EXPECT_EQ(r.point_cam_m, sif);
  EXPECT_NEAR(r.separation_m, 0.0003, 1e-12);
  EXPECT_NEAR(r.sif_along_m, 0.020, 1e-12);

  // Across the billet the threshold holds as before: 1.2 mm across is a wrong match.
  const Eigen::Vector3d wrong = kProj + 0.020 * axis + 0.0012 * across;
  const auto w = fuse(kProj, wrong, along, axis);
  EXPECT_EQ(w.branch, FusionBranch::kProjectionDisagree);
  EXPECT_EQ(w.point_cam_m, kProj);
}

TEST(Fusion, AlongFromTheDescriptorWithoutTheBilletsAxisIsRefused) {
  FusionConfig along;
  along.along_from_descriptor = true;
  for (const std::optional<Eigen::Vector3d>& axis :
       {std::optional<Eigen::Vector3d>(), std::optional<Eigen::Vector3d>(Eigen::Vector3d(0, 2, 0)),
        std::optional<Eigen::Vector3d>(Eigen::Vector3d(NAN, 1, 0))}) {
    const auto r = fuse(kProj, kProj, along, axis);
    EXPECT_FALSE(r.ok);
    EXPECT_NE(r.message.find("along_from_descriptor"), std::string::npos) << r.message;
  }
  // Without a P_sif there is nothing to judge along: no axis is needed.
  const auto no_match = fuse(kProj, std::nullopt, along);
  ASSERT_TRUE(no_match.ok) << no_match.message;
  EXPECT_EQ(no_match.branch, FusionBranch::kProjectionNoMatch);
  // Off, no axis is needed, and the place along is not measured.
  const auto off = fuse(kProj, kProj + Eigen::Vector3d(0, 0.01, 0));
  ASSERT_TRUE(off.ok);
  EXPECT_EQ(off.sif_along_m, 0.0);
}
