#pragma once
// A 3D camera frame as the pipeline sees it: points in the 3D camera frame C3 (x_3d, y_3d along
// travel, z_3d down the optical axis), in metres.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace billetmark::pipeline {

/// Pinhole intrinsics of an organized frame: pixel (u = column, v = row) looks along
/// ((u - cx) / fx, (v - cy) / fy, 1).
struct PinholeIntrinsics {
  double fx_px = 0.0;  ///< focal length along u, pixels
  double fy_px = 0.0;  ///< focal length along v, pixels
  double cx_px = 0.0;  ///< principal point column, pixels
  double cy_px = 0.0;  ///< principal point row, pixels
  std::string validate() const;
};

/// Points of one 3D frame, metres, camera frame C3. Organized when height > 1: the point of
/// pixel (row, col) is points[row * width + col]. Invalid pixels hold NaN coordinates.
struct PointCloud {
  int width = 0;
  int height = 0;
  std::vector<Eigen::Vector3f> points;
  std::optional<PinholeIntrinsics> intrinsics;  ///< known for frames made from a depth image

  bool organized() const { return height > 1 && width > 1; }
  bool empty() const { return points.empty(); }
  std::size_t size() const { return points.size(); }
  const Eigen::Vector3f& at(int row, int col) const {
    return points[static_cast<std::size_t>(row) * static_cast<std::size_t>(width) +
                  static_cast<std::size_t>(col)];
  }
};

inline bool isValidPoint(const Eigen::Vector3f& p) {
  return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z());
}

/// Number of points with finite coordinates.
std::size_t countValid(const PointCloud& cloud);

/// Organized cloud from a depth image (depth along the optical axis, metres; non-finite or
/// non-positive depth = no return). Empty when depth_m does not hold width * height values.
PointCloud cloudFromDepth(const std::vector<float>& depth_m, int width, int height,
                          const PinholeIntrinsics& intrinsics);

/// Organized cloud from a Z16 depth image with its depth scale (metres per count; 0 = no return).
/// Empty when depth does not hold width * height values.
PointCloud cloudFromZ16(const std::vector<std::uint16_t>& depth, int width, int height,
                        double depth_scale_m, const PinholeIntrinsics& intrinsics);

/// The same from every step-th pixel of every step-th row: a (width + step - 1) / step by
/// (height + step - 1) / step organized cloud whose intrinsics are those of the image scaled by
/// 1 / step (its pixel (r, c) is the image's (step r, step c)). step 1: cloudFromZ16.
PointCloud cloudFromZ16(const std::vector<std::uint16_t>& depth, int width, int height,
                        double depth_scale_m, const PinholeIntrinsics& intrinsics, int step);

/// Every step-th point of every step-th row of an organized cloud, its intrinsics (if known)
/// scaled as cloudFromZ16's. An unorganized cloud, or step 1, is returned as it is.
PointCloud decimated(const PointCloud& cloud, int step);

/// Pinhole intrinsics fitted to an organized cloud by least squares on a sample of its valid
/// points (v = cy + fy y/z, u = cx + fx x/z). Empty when the cloud does not fit a pinhole model
/// (RMS above max_rms_px) or has too few valid points.
std::optional<PinholeIntrinsics> fitIntrinsics(const PointCloud& cloud, double max_rms_px = 0.5);

/// An organized version of an unorganized cloud: the points re-gridded through a virtual pinhole
/// at the origin whose pixel pitch matches the cloud's mean angular density; where two points
/// fall into one pixel the nearer is kept. An organized input is returned unchanged.
PointCloud organize(const PointCloud& cloud);

}  // namespace billetmark::pipeline
