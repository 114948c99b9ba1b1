#pragma once
// What the two face extractors share: configuration checks, the crop, face assignment by
// orientation, the least-squares refit, and the last stage that turns two planes and their
// inliers into edges at y_3d = 0, the ridge and the pose. Internal to the pipeline.

#include <chrono>
#include <string>
#include <vector>

#include "pipeline/face_extraction.hpp"

namespace billetmark::pipeline::detail {

/// Adds the time since the previous lap to result.timings under `step`.
class StepClock {
 public:
  explicit StepClock(FaceExtractionResult& result) : result_(result) {}
  void lap(const char* step) {
    const auto now = std::chrono::steady_clock::now();
    result_.timings.push_back(
        {step, std::chrono::duration<double, std::milli>(now - last_).count()});
    last_ = now;
  }

 private:
  FaceExtractionResult& result_;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

/// A grown region: pixel indices into the organized cloud and its mean normal.
struct Region {
  std::vector<int> pixels;
  Eigen::Vector3d mean_normal = Eigen::Vector3d::Zero();
};

/// Sets status and message; returns false so callers can `return fail(...)`.
bool fail(FaceExtractionResult& r, FaceExtractionStatus s, std::string message);

/// Common entry checks (config, empty cloud, no valid point); fills input_points.
bool checkInput(const PointCloud& cloud, const FaceExtractionConfig& config,
                FaceExtractionResult& r);

bool insideCropBox(const Eigen::Vector3f& p, const FaceExtractionConfig& c);

/// Face A and B normals the camera expects at nominal.
Eigen::Vector3d nominalNormal(Face face, const FaceExtractionConfig& c);

/// Picks the largest region whose normal lies within max_face_tilt_deg of each face's nominal
/// normal. Returns (index of A, index of B), -1 where none fits.
std::pair<int, int> assignFaces(const std::vector<Region>& regions, const FaceExtractionConfig& c);

/// Least-squares refit of `plane` on the pixels within ransac_distance_m of it, twice; returns
/// the inlier pixels and fills inliers/rms. False when the fit degenerates.
bool refinePlane(const PointCloud& cloud, const std::vector<int>& pixels,
                 const FaceExtractionConfig& c, FaceFit& fit, std::vector<int>& inliers);

/// From the planes and inliers of both faces: checks the angles, intersects the ridge, walks each
/// face to its outer edge on the rows near y_3d = 0, and fills x_min, x_max, L', the measured
/// width and the pose. Sets status kOk or the reason it failed.
bool finishFaces(const PointCloud& cloud, const std::vector<int>& inliers_a,
                 const std::vector<int>& inliers_b, const FaceExtractionConfig& c,
                 FaceExtractionResult& r);

}  // namespace billetmark::pipeline::detail

namespace billetmark::pipeline::detail {
std::unique_ptr<FaceExtractor> makeFastFaceExtractor(const FaceExtractionConfig& config);
std::unique_ptr<FaceExtractor> makePaperFaceExtractor(const FaceExtractionConfig& config);
}  // namespace billetmark::pipeline::detail
