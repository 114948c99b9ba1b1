#pragma once
// A scene for ParaView: one multiblock file (.vtm) with its .vtp pieces in a folder beside it,
// written without a display. World frame W, metres. Blocks, by name:
//   billet_<i>        the surface of billet i (triangles; point data "region", "perimeter_m",
//                     "along_m")
//   rollers           every V-roller (triangles)
//   floor             the floor square (when enabled)
//   flaw_lines        one polyline per flaw on its centre line (cell data "billet", "flaw_id",
//                     "face", "width_m")
//   chalk             one polyline per chalk stroke (cell data "billet", "flaw_id", "width_m")
//   cloud_<j>         3D frame j as points in W (point data "intensity", "depth_m", "effects")
//   camera_<name>     a camera's frustum as lines (for each camera marker)
// VTK stays inside vtk_export.cpp.

#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "render/depth_camera.hpp"
#include "render/scene_state.hpp"
#include "sim/analytic_cloud.hpp"

namespace billetmark::render {

/// A camera to draw as a frustum: its pose, intrinsics, and how far the pyramid reaches.
struct VtkCameraMarker {
  std::string name = "camera";
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();
  sim::CameraIntrinsics intrinsics;
  double range_m = 0.3;  ///< pyramid depth, m
};

struct VtkExportOptions {
  double billet_ring_spacing_m = 0.05;  ///< tessellation along the billets, m
  double billet_across_step_m = 0.01;   ///< tessellation across the faces, m
  int cloud_stride = 1;                 ///< keep every n-th pixel in u and v (>= 1)
};

/// Writes `vtm_path` (must end in ".vtm") and its pieces. Returns "" on success, else the problem.
std::string writeVtkScene(const std::string& vtm_path, const SceneState& scene,
                          const std::vector<const DepthCapture*>& clouds = {},
                          const std::vector<VtkCameraMarker>& cameras = {},
                          const VtkExportOptions& options = {});

}  // namespace billetmark::render
