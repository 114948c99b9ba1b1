#pragma once
// Triangle meshes of the scene in W (double precision), shared by the renderer (which converts
// them per camera) and the VTK export.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "render/scene_state.hpp"

namespace billetmark::render::detail {

enum MeshKind : std::uint32_t { kMeshBillet = 0, kMeshRoller = 1, kMeshFloor = 2, kMeshBilletEnd = 3 };

struct MeshVertex {
  Eigen::Vector3d p;     ///< W, m
  Eigen::Vector3d n;     ///< W, unit, outward
  Eigen::Vector2d surf;  ///< billets: (perimeter in [-L, 3L], along); ends: (x_B, z_B); others: texture coords, m
  std::uint32_t kind = kMeshBillet;
  std::uint32_t owner = 0;  ///< billet or roller index
};

struct Mesh {
  std::vector<MeshVertex> vertices;
  std::vector<std::uint32_t> indices;  ///< triangles, counter-clockwise seen from outside
  void clear() {
    vertices.clear();
    indices.clear();
  }
};

struct BilletTessellation {
  double ring_step_m = 0.004;    ///< spacing of cross-sections along the billet, m
  double across_step_m = 0.004;  ///< subdivision of the flat faces, m
  int corner_segments = 6;       ///< segments of each rounded corner
};

/// Perimeter samples of the cross-section, as strips (one per flat face and per corner arc) in
/// [-L, 3L], seam on the bottom corner.
std::vector<std::vector<double>> sectionStrips(const sim::BilletGeometry& g, double across_step_m,
                                               int corner_segments);

/// Appends billet `index`'s surface over along in [a0, a1] (clamped to the billet), with its head
/// or tail face when in range. With `eye_world`, strips (faces, corner arcs) that face away from
/// that point over the whole interval are left out.
void appendBillet(const BilletInstance& billet, std::uint32_t index, double a0, double a1,
                  const BilletTessellation& t, Mesh& out, const Eigen::Vector3d* eye_world = nullptr);

/// Appends a V-roller, `segments` around.
void appendRoller(const RollerGeometry& roller, std::uint32_t index, int segments, Mesh& out);

/// Appends the floor over [x0, x1] x [y0, y1] as an nx x ny grid.
void appendFloor(const FloorPlane& floor, double x0, double x1, double y0, double y1, int nx, int ny,
                 Mesh& out);

/// Point and normal of billet `billet` at sheet coordinates, in W.
Eigen::Vector3d billetPointWorld(const BilletInstance& billet, double perimeter_m, double along_m,
                                 Eigen::Vector3d* normal_world);

/// Axis point (centre of the cross-section) of the deformed billet at `along_m`, in W.
Eigen::Vector3d billetAxisWorld(const BilletInstance& billet, double along_m);

}  // namespace billetmark::render::detail
