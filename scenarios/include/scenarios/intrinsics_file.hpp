#pragma once
// Intrinsics of a depth PNG: pinhole parameters in pixels and the depth scale in mm per count.

#include <string>

#include "pipeline/point_cloud.hpp"
#include "scenarios/config_error.hpp"

namespace billetmark::scenarios {

struct DepthIntrinsicsFile {
  pipeline::PinholeIntrinsics intrinsics;
  int width = 0, height = 0;        ///< 0 = not stated (then not checked against the image)
  double depth_scale_m = 1e-4;      ///< metres per depth count (file key: depth_scale_mm)
};

/// Keys: fx_px, fy_px, cx_px, cy_px, depth_scale_mm, optional width, height.
DepthIntrinsicsFile loadDepthIntrinsicsFile(const std::string& path);
void saveDepthIntrinsicsFile(const std::string& path, const DepthIntrinsicsFile& file);

}  // namespace billetmark::scenarios
