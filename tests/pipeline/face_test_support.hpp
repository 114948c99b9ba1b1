#pragma once
// Shared by the face extraction tests and benchmarks: analytic frames as pipeline clouds, and
// the point Eq. 5 gives on the generator's exact faces.

#include <Eigen/Core>

#include "pipeline/face_extraction.hpp"
#include "pipeline/point_cloud.hpp"
#include "pipeline/projection.hpp"
#include "sim/analytic_cloud.hpp"

namespace billetmark::testing {

inline pipeline::PointCloud toCloud(const sim::DepthFrame& f) {
  const auto& k = f.intrinsics;
  return pipeline::cloudFromDepth(f.depth_m, k.width, k.height,
                                  {k.fx_px, k.fy_px, k.cx_px, k.cy_px});
}

/// The exact face as a FaceFit, so that the pipeline's own Eq. 5 gives the reference point.
inline pipeline::FaceFit exactFace(const sim::FaceTruth& t) {
  pipeline::FaceFit f;
  f.found = true;
  f.plane.normal = t.normal;
  f.plane.offset_m = t.offset_m;
  f.x_min_m = t.xmin_at_y0.x();
  f.x_max_m = t.xmax_at_y0.x();
  f.edge_min_at_y0 = t.xmin_at_y0;
  f.edge_max_at_y0 = t.xmax_at_y0;
  f.width_x_m = f.x_max_m - f.x_min_m;
  return f;
}

/// A frame at the test resolution: the full camera's focal length (same pixel pitch on the
/// billet, about 0.39 mm at the ridge), a smaller window.
inline sim::AnalyticSceneConfig testScene(int width = 800, int height = 320) {
  sim::AnalyticSceneConfig s;
  s.camera = sim::croppedIntrinsics(s.camera, width, height);
  return s;
}

}  // namespace billetmark::testing
