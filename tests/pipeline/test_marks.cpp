// The static calibration's chalk marks found in a 2D camera's frames (pipeline/marks.hpp).
#include "pipeline/marks.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>

namespace billetmark::pipeline {
namespace {

/// A resting billet's frame: a background with noise, the same in both frames but for the noise.
cv::Mat frame(int w, int h, std::uint32_t seed) {
  cv::Mat m(h, w, CV_8UC1);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(-6, 6);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) m.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(60 + (c % 37) + noise(rng));
  return m;
}

/// A round chalk mark of `radius_px` (a Gaussian edge) added at (u, v).
void addMark(cv::Mat& m, double u, double v, double radius_px, int peak) {
  for (int r = 0; r < m.rows; ++r) {
    for (int c = 0; c < m.cols; ++c) {
      const double d = std::hypot(c - u, r - v);
      const double a = peak / (1.0 + std::exp((d - radius_px) / 0.8));
      const int x = m.at<std::uint8_t>(r, c) + static_cast<int>(std::lround(a));
      m.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(std::min(255, x));
    }
  }
}

DetectionCameraConfig camera(int w, int h) {
  DetectionCameraConfig cam;
  cam.width_px = w;
  cam.height_px = h;
  cam.mm_per_px = 0.1;
  cam.x_origin_px = 40.0;
  return cam;
}

TEST(Marks, EachNewMarkIsFoundWithItsX2d) {
  const int w = 400, h = 240;
  const cv::Mat before = frame(w, h, 1);
  cv::Mat after = frame(w, h, 2);
  addMark(after, 290.3, 60.2, 6.0, 120);
  addMark(after, 100.7, 180.5, 5.0, 120);
  addMark(after, 201.0, 120.0, 7.0, 120);
  const MarkFinderResult r = findMarks(before, after, camera(w, h));
  ASSERT_TRUE(r.ok()) << r.error;
  ASSERT_EQ(r.marks.size(), 3u);
  // By x_2d, each within 0.1 px of where it was put.
  const double u[3] = {100.7, 201.0, 290.3}, v[3] = {180.5, 120.0, 60.2};
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(r.marks[i].u_px, u[i], 0.1) << i;
    EXPECT_NEAR(r.marks[i].v_px, v[i], 0.1) << i;
    EXPECT_NEAR(r.marks[i].x2d_mm, (u[i] - 40.0) * 0.1, 0.01) << i;
    EXPECT_GT(r.marks[i].area_px, 50);
  }
  // The other mounting: x_2d grows toward lower columns.
  DetectionCameraConfig flipped = camera(w, h);
  flipped.flip_columns = true;
  flipped.x_origin_px = 360.0;
  const MarkFinderResult f = findMarks(before, after, flipped);
  ASSERT_EQ(f.marks.size(), 3u);
  EXPECT_NEAR(f.marks.front().x2d_mm, (360.0 - 290.3) * 0.1, 0.01);
  // 16-bit frames of the same scene give the same marks.
  cv::Mat b16, a16;
  before.convertTo(b16, CV_16U, 256.0);
  after.convertTo(a16, CV_16U, 256.0);
  const MarkFinderResult r16 = findMarks(b16, a16, camera(w, h));
  ASSERT_EQ(r16.marks.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(r16.marks[i].u_px, r.marks[i].u_px, 1e-9);
}

TEST(Marks, SpecksAndAChangeOfLightAreNotMarks) {
  const int w = 300, h = 200;
  const cv::Mat before = frame(w, h, 3);
  cv::Mat after = frame(w, h, 4);
  after.at<std::uint8_t>(50, 50) = 255;  // a hot pixel
  addMark(after, 150.0, 100.0, 6.0, 120);
  MarkFinderResult r = findMarks(before, after, camera(w, h));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r.marks.size(), 1u);
  EXPECT_EQ(r.rejected_small, 1);
  // The light came up over the whole frame: one blob, too large to be a mark.
  cv::Mat bright = before + cv::Scalar(80);
  r = findMarks(before, bright, camera(w, h));
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r.marks.empty());
  EXPECT_EQ(r.rejected_large, 1);
}

TEST(Marks, RefusesFramesThatCannotBeCompared) {
  const cv::Mat a = frame(100, 80, 5);
  const cv::Mat b = frame(120, 80, 6);
  EXPECT_NE(findMarks(a, b, camera(100, 80)).error.find("differ in size"), std::string::npos);
  EXPECT_NE(findMarks(cv::Mat(), a, camera(100, 80)).error.find("empty"), std::string::npos);
  cv::Mat colour(80, 100, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_NE(findMarks(colour, colour, camera(100, 80)).error.find("grey"), std::string::npos);
  MarkFinderConfig bad;
  bad.max_area_px = 5;
  EXPECT_NE(findMarks(a, a, camera(100, 80), bad).error.find("max_area_px"), std::string::npos);
}

}  // namespace
}  // namespace billetmark::pipeline
