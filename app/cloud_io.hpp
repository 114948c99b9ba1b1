#pragma once
// Reading and writing 3D camera frames: PCD (organized or not) and PLY in millimetres, and a
// 16-bit depth PNG with an intrinsics file. Everything becomes a pipeline::PointCloud in metres.

#include <string>
#include <utility>

#include "cli_error.hpp"

#include "pipeline/point_cloud.hpp"

namespace billetmark::app {

struct CloudReadOptions {
  std::string intrinsics_path;      ///< for depth PNGs; default: the PNG's path with .yaml
  double min_plausible_depth_mm = 50.0;    ///< median depth below this: not millimetres
  double max_plausible_depth_mm = 10000.0; ///< median depth above this: not millimetres
};

/// A frame that could not be read: a CliError with a status, `no_cloud` (the file holds no point,
/// or no valid one) or `unreadable_cloud` (missing, of an unknown format, corrupt, truncated, or
/// not in millimetres).
class CloudReadError : public CliError {
 public:
  CloudReadError(std::string status, const std::string& message) : CliError(message), status_(std::move(status)) {}
  const std::string& status() const { return status_; }

 private:
  std::string status_;
};

/// Loads a frame by its extension (.pcd, .ply, .png). Throws CloudReadError with one clear line
/// for a missing, unreadable or corrupt file, a cloud without valid points, or one not in
/// millimetres.
pipeline::PointCloud readCloud(const std::string& path, const CloudReadOptions& options = {});

/// Writes a frame in millimetres by extension: .pcd (binary, organized kept), .ply (ASCII).
void writeCloud(const std::string& path, const pipeline::PointCloud& cloud);

/// Writes an organized frame as a 16-bit depth PNG (depth along the optical axis) and its
/// intrinsics file beside it (same path, .yaml). The cloud must carry intrinsics.
void writeDepthPng(const std::string& path, const pipeline::PointCloud& cloud,
                   double depth_scale_mm = 0.1);

}  // namespace billetmark::app
