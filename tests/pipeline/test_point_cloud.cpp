// Depth images to organized clouds: back-projection through the pinhole, no-return pixels,
// and inputs whose size does not match the image.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "pipeline/point_cloud.hpp"

namespace bm = billetmark;

namespace {

const bm::pipeline::PinholeIntrinsics kK{800.0, 820.0, 3.5, 2.0};

TEST(PointCloud, Z16BackProjectsEveryPixelThroughThePinhole) {
  const int w = 8, h = 5;
  const double scale = 1.0e-4;  // 0.1 mm per count
  std::vector<std::uint16_t> z16(static_cast<std::size_t>(w * h));
  for (std::size_t i = 0; i < z16.size(); ++i) z16[i] = static_cast<std::uint16_t>(5000 + 37 * i);
  z16[3] = 0;  // no return
  const bm::pipeline::PointCloud c = bm::pipeline::cloudFromZ16(z16, w, h, scale, kK);
  ASSERT_EQ(c.width, w);
  ASSERT_EQ(c.height, h);
  ASSERT_TRUE(c.intrinsics.has_value());
  EXPECT_EQ(bm::pipeline::countValid(c), z16.size() - 1);
  EXPECT_FALSE(bm::pipeline::isValidPoint(c.at(0, 3)));
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const std::size_t i = static_cast<std::size_t>(v * w + u);
      if (z16[i] == 0) continue;
      const double z = z16[i] * scale;
      const Eigen::Vector3f& p = c.at(v, u);
      EXPECT_NEAR(p.z(), z, 1e-6);
      EXPECT_NEAR(p.x(), (u - kK.cx_px) / kK.fx_px * z, 1e-6);
      EXPECT_NEAR(p.y(), (v - kK.cy_px) / kK.fy_px * z, 1e-6);
    }
  }
}

// Every step-th pixel of every step-th row, from the depth image or from its cloud: the same
// points as the full cloud's at those pixels, and intrinsics that project each one back onto its
// pixel of the smaller grid.
TEST(PointCloud, DecimatedCloudsAreTheFullCloudsPointsWithScaledIntrinsics) {
  const int w = 9, h = 7, step = 2;
  const double scale = 1.0e-4;
  std::vector<std::uint16_t> z16(static_cast<std::size_t>(w * h));
  for (std::size_t i = 0; i < z16.size(); ++i) z16[i] = static_cast<std::uint16_t>(5000 + 53 * i);
  z16[2 * w + 4] = 0;  // no return, on a kept pixel
  const bm::pipeline::PointCloud full = bm::pipeline::cloudFromZ16(z16, w, h, scale, kK);
  const bm::pipeline::PointCloud a = bm::pipeline::cloudFromZ16(z16, w, h, scale, kK, step);
  const bm::pipeline::PointCloud b = bm::pipeline::decimated(full, step);
  for (const bm::pipeline::PointCloud* c : {&a, &b}) {
    ASSERT_EQ(c->width, 5);
    ASSERT_EQ(c->height, 4);
    ASSERT_EQ(c->size(), 20u);
    ASSERT_TRUE(c->intrinsics.has_value());
    const bm::pipeline::PinholeIntrinsics& k = *c->intrinsics;
    EXPECT_DOUBLE_EQ(k.fx_px, kK.fx_px / step);
    EXPECT_DOUBLE_EQ(k.cy_px, kK.cy_px / step);
    EXPECT_FALSE(bm::pipeline::isValidPoint(c->at(1, 2)));
    for (int r = 0; r < c->height; ++r) {
      for (int col = 0; col < c->width; ++col) {
        const Eigen::Vector3f& p = c->at(r, col);
        if (!bm::pipeline::isValidPoint(p)) continue;
        EXPECT_EQ(p, full.at(step * r, step * col));
        EXPECT_NEAR(k.fx_px * p.x() / p.z() + k.cx_px, col, 1e-4);
        EXPECT_NEAR(k.fy_px * p.y() / p.z() + k.cy_px, r, 1e-4);
      }
    }
  }
  EXPECT_EQ(bm::pipeline::countValid(a), 19u);
  EXPECT_EQ(bm::pipeline::decimated(full, 1).size(), full.size());
  EXPECT_TRUE(bm::pipeline::cloudFromZ16(z16, w + 1, h, scale, kK, step).empty()) << "size mismatch";
}

TEST(PointCloud, DepthWithoutReturnsAndNonFiniteValuesGivesInvalidPoints) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> depth{0.5f, 0.0f, -1.0f, nan, std::numeric_limits<float>::infinity(), 0.6f};
  const bm::pipeline::PointCloud c = bm::pipeline::cloudFromDepth(depth, 3, 2, kK);
  ASSERT_EQ(c.size(), depth.size());
  EXPECT_EQ(bm::pipeline::countValid(c), 2u);
  EXPECT_TRUE(bm::pipeline::isValidPoint(c.at(0, 0)));
  EXPECT_TRUE(bm::pipeline::isValidPoint(c.at(1, 2)));
  EXPECT_NEAR(c.at(1, 2).z(), 0.6, 1e-7);
}

TEST(PointCloud, SizeMismatchGivesAnEmptyCloudNotAnOverrun) {
  const std::vector<std::uint16_t> z16(10, 1000);
  EXPECT_TRUE(bm::pipeline::cloudFromZ16(z16, 4, 3, 1e-4, kK).empty());
  EXPECT_TRUE(bm::pipeline::cloudFromZ16(z16, -2, -5, 1e-4, kK).empty());
  const std::vector<float> depth(12, 0.5f);
  EXPECT_TRUE(bm::pipeline::cloudFromDepth(depth, 4, 4, kK).empty());
  EXPECT_EQ(bm::pipeline::cloudFromDepth(depth, 4, 3, kK).size(), 12u);
}

}  // namespace
