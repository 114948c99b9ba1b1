#pragma once
// Chalk marks found in a 2D camera's frame: what became brighter between a frame before the
// marks were made and one after, as connected blobs. The static 2D-camera calibration pairs each
// mark's x_2d with the robot's contact point that made it (billetmark marks, calibrate
// --mt-pairs).

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "pipeline/detection.hpp"

namespace billetmark::pipeline {

struct MarkFinderConfig {
  int min_increase = 40;    ///< grey levels (of an 8-bit frame; scaled for 16-bit) a mark pixel gains
  int min_area_px = 20;     ///< smaller blobs are noise or a hot pixel
  int max_area_px = 20000;  ///< larger ones are a change of light or of the billet's place
  std::string validate() const;
};

struct Mark {
  double u_px = 0.0, v_px = 0.0;  ///< centroid weighted by the gain in brightness
  int area_px = 0;
  double x2d_mm = 0.0;            ///< across the face from its reference edge, as the detector maps columns
};

struct MarkFinderResult {
  std::string error;              ///< why nothing could be looked for; empty when it could
  std::vector<Mark> marks;        ///< by x_2d
  int rejected_small = 0, rejected_large = 0;
  bool ok() const { return error.empty(); }
};

/// The marks in `after` that `before` lacks: both frames of one camera, same size and type
/// (CV_8UC1 or CV_16UC1), the billet resting between them. x_2d through `camera` (x_origin_px,
/// flip_columns, mm_per_px), as the detector maps a column.
MarkFinderResult findMarks(const cv::Mat& before, const cv::Mat& after, const DetectionCameraConfig& camera,
                           const MarkFinderConfig& config = {});

}  // namespace billetmark::pipeline
