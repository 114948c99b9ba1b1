// Eq. 6: every branch, the threshold's edge, and bad input.
#include <gtest/gtest.h>

#include <cmath>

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
