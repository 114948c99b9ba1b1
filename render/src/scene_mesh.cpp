#include "scene_mesh.hpp"

#include <algorithm>
#include <cmath>

#include "render/billet_surface.hpp"

namespace billetmark::render::detail {
namespace {

constexpr double kPi = 3.14159265358979323846;

/// Adds triangle (a, b, c), flipped if its geometric normal disagrees with the vertex normals.
void addTriangle(Mesh& m, std::uint32_t a, std::uint32_t b, std::uint32_t c) {
  const Eigen::Vector3d& pa = m.vertices[a].p;
  const Eigen::Vector3d g = (m.vertices[b].p - pa).cross(m.vertices[c].p - pa);
  if (g.squaredNorm() == 0.0) return;
  const Eigen::Vector3d n = m.vertices[a].n + m.vertices[b].n + m.vertices[c].n;
  if (g.dot(n) < 0.0) std::swap(b, c);
  m.indices.push_back(a);
  m.indices.push_back(b);
  m.indices.push_back(c);
}

/// Grid of rows x cols vertices starting at `first`, row-major: two triangles per cell.
void addGrid(Mesh& m, std::uint32_t first, int rows, int cols) {
  for (int i = 0; i + 1 < rows; ++i) {
    for (int j = 0; j + 1 < cols; ++j) {
      const std::uint32_t v00 = first + static_cast<std::uint32_t>(i * cols + j);
      const std::uint32_t v01 = v00 + 1;
      const std::uint32_t v10 = v00 + static_cast<std::uint32_t>(cols);
      const std::uint32_t v11 = v10 + 1;
      addTriangle(m, v00, v10, v01);
      addTriangle(m, v10, v11, v01);
    }
  }
}

std::vector<double> ringPositions(double a0, double a1, double step) {
  std::vector<double> out;
  out.push_back(a0);
  // Interior rings on a global grid, so the tessellation does not shift as the view moves.
  double a = (std::floor(a0 / step) + 1.0) * step;
  for (; a < a1 - 0.25 * step; a += step) out.push_back(a);
  out.push_back(a1);
  return out;
}

}  // namespace

std::vector<std::vector<double>> sectionStrips(const sim::BilletGeometry& g, double across_step_m,
                                               int corner_segments) {
  const double L = g.width_m;
  const double r = g.corner_radius_m;
  std::vector<std::vector<double>> strips;
  auto arc = [&](double from, double to, int n) {
    std::vector<double> s;
    for (int i = 0; i <= n; ++i) s.push_back(from + (to - from) * i / n);
    strips.push_back(std::move(s));
  };
  const int n_flat = std::max(1, static_cast<int>(std::ceil((L - 2.0 * r) / across_step_m)));
  const int n_corner = std::max(2, corner_segments);
  // Bottom corner's second half, then flat/corner alternately, then the bottom's first half.
  if (r > 0.0) arc(-L, -L + r, std::max(1, n_corner / 2));
  // Sharp corners (r = 0): a flat strip's far end would be evaluated on the next side, with that
  // side's normal, and its shading and the 3D camera's dropouts would blend across the whole face.
  // It ends a hair short of the corner instead.
  const double sharp_end = r > 0.0 ? 0.0 : 1e-9;
  for (int k = -1; k < 3; ++k) {
    arc(k * L + r, (k + 1) * L - r - sharp_end, n_flat);
    if (k < 2 && r > 0.0) arc((k + 1) * L - r, (k + 1) * L + r, n_corner);
  }
  if (r > 0.0) arc(3 * L - r, 3 * L, std::max(1, n_corner / 2));
  return strips;
}

Eigen::Vector3d billetPointWorld(const BilletInstance& b, double perimeter_m, double along_m,
                                 Eigen::Vector3d* normal_world) {
  Eigen::Vector3d n;
  const Eigen::Vector3d p = surfacePoint(b.geometry, perimeter_m, along_m, &n);
  if (normal_world != nullptr) *normal_world = b.T_world_billet.linear() * n;
  return b.T_world_billet * p;
}

Eigen::Vector3d billetAxisWorld(const BilletInstance& b, double along_m) {
  const Eigen::Vector3d c = sim::centreAxisOffset(b.geometry) + Eigen::Vector3d(0.0, -along_m, 0.0);
  return b.T_world_billet * sim::deformBilletPoint(b.geometry, c);
}

void appendBillet(const BilletInstance& billet, std::uint32_t index, double a0, double a1,
                  const BilletTessellation& t, Mesh& out, const Eigen::Vector3d* eye_world) {
  const sim::BilletGeometry& g = billet.geometry;
  a0 = std::max(a0, 0.0);
  a1 = std::min(a1, g.length_m);
  if (!(a1 > a0)) return;
  const std::vector<double> rings = ringPositions(a0, a1, t.ring_step_m);
  const auto strips = sectionStrips(g, t.across_step_m, t.corner_segments);
  const int rows = static_cast<int>(rings.size());
  // The deformation of each ring (sim::deformBilletPoint): twist about the centre axis, then bow.
  struct Ring {
    double a, c, s, dx;
  };
  std::vector<Ring> ring(rings.size());
  for (std::size_t i = 0; i < rings.size(); ++i) {
    const double a = rings[i];
    const double th = g.twist_rad_per_m * a;
    const double u = g.length_m > 0.0 ? 2.0 * a / g.length_m - 1.0 : 0.0;
    ring[i] = {a, std::cos(th), std::sin(th), g.bow_m * (1.0 - u * u)};
  }
  const Eigen::Vector3d axis = sim::centreAxisOffset(g);
  const Eigen::Matrix3d R = billet.T_world_billet.linear();
  const Eigen::Vector3d tr = billet.T_world_billet.translation();
  Eigen::Vector3d eye_b = Eigen::Vector3d::Zero();
  if (eye_world != nullptr) eye_b = billet.T_world_billet.inverse() * *eye_world;
  auto place = [&](const Ring& r, const Eigen::Vector3d& p, const Eigen::Vector3d& n, Eigen::Vector3d& pb,
                   Eigen::Vector3d& nb) {
    const double x = p.x() - axis.x();
    const double z = p.z() - axis.z();
    pb = Eigen::Vector3d(axis.x() + r.c * x + r.s * z + r.dx, -r.a, axis.z() - r.s * x + r.c * z);
    nb = Eigen::Vector3d(r.c * n.x() + r.s * n.z(), 0.0, -r.s * n.x() + r.c * n.z());
  };
  std::vector<Eigen::Vector3d> sp;
  std::vector<Eigen::Vector3d> sn;
  for (const std::vector<double>& strip : strips) {
    sp.resize(strip.size());
    sn.resize(strip.size());
    for (std::size_t j = 0; j < strip.size(); ++j) sp[j] = straightSurfacePoint(g, strip[j], 0.0, &sn[j]);
    if (eye_world != nullptr) {
      bool facing = false;
      for (const std::size_t ri : {std::size_t{0}, ring.size() / 2, ring.size() - 1}) {
        for (std::size_t j = 0; j < strip.size() && !facing; ++j) {
          Eigen::Vector3d pb, nb;
          place(ring[ri], sp[j], sn[j], pb, nb);
          facing = nb.dot(eye_b - pb) > -1e-3;
        }
      }
      if (!facing) continue;
    }
    const std::uint32_t first = static_cast<std::uint32_t>(out.vertices.size());
    for (const Ring& r : ring) {
      for (std::size_t j = 0; j < strip.size(); ++j) {
        Eigen::Vector3d pb, nb;
        place(r, sp[j], sn[j], pb, nb);
        MeshVertex v;
        v.p = R * pb + tr;
        v.n = R * nb;
        v.surf = Eigen::Vector2d(strip[j], r.a);
        v.kind = kMeshBillet;
        v.owner = index;
        out.vertices.push_back(v);
      }
    }
    addGrid(out, first, rows, static_cast<int>(strip.size()));
  }
  // Head (along 0, facing +Y_B) and tail (along = length, facing -Y_B) faces.
  for (const double end : {0.0, g.length_m}) {
    if (end < a0 - 1e-12 || end > a1 + 1e-12) continue;
    const double sign = end == 0.0 ? 1.0 : -1.0;
    const Eigen::Vector3d n_world = billet.T_world_billet.linear() * Eigen::Vector3d(0.0, sign, 0.0);
    const std::uint32_t centre = static_cast<std::uint32_t>(out.vertices.size());
    MeshVertex c;
    const Eigen::Vector3d axis_b =
        sim::deformBilletPoint(g, sim::centreAxisOffset(g) + Eigen::Vector3d(0.0, -end, 0.0));
    c.p = billet.T_world_billet * axis_b;
    c.n = n_world;
    c.surf = Eigen::Vector2d(0.0, sim::centreAxisOffset(g).z());
    c.kind = kMeshBilletEnd;
    c.owner = index;
    out.vertices.push_back(c);
    std::vector<std::uint32_t> cap_ring;
    for (const std::vector<double>& strip : strips) {
      for (std::size_t j = 0; j + 1 < strip.size(); ++j) {
        MeshVertex v;
        const Eigen::Vector3d straight = straightSurfacePoint(g, strip[j], end);
        v.p = billet.T_world_billet * sim::deformBilletPoint(g, straight);
        v.n = n_world;
        v.surf = Eigen::Vector2d(straight.x(), straight.z());
        v.kind = kMeshBilletEnd;
        v.owner = index;
        cap_ring.push_back(static_cast<std::uint32_t>(out.vertices.size()));
        out.vertices.push_back(v);
      }
    }
    for (std::size_t j = 0; j < cap_ring.size(); ++j) {
      addTriangle(out, centre, cap_ring[j], cap_ring[(j + 1) % cap_ring.size()]);
    }
  }
}

void appendRoller(const RollerGeometry& r, std::uint32_t index, int segments, Mesh& out) {
  const double rf = r.groove_radius_m + r.groove_depth_m;
  const double xf = r.groove_depth_m;
  const double hw = r.half_width_m;
  // Profile (x along the axis, radius), end to end.
  const std::vector<Eigen::Vector2d> profile = {{-hw, 0.0}, {-hw, rf}, {-xf, rf}, {0.0, r.groove_radius_m},
                                                {xf, rf},   {hw, rf},  {hw, 0.0}};
  const Eigen::Vector3d centre(r.centre_x_m, r.y_m, r.z_m);
  for (std::size_t k = 0; k + 1 < profile.size(); ++k) {
    const Eigen::Vector2d a = profile[k];
    const Eigen::Vector2d b = profile[k + 1];
    const Eigen::Vector2d d = b - a;
    const Eigen::Vector2d n2 = Eigen::Vector2d(-d.y(), d.x()).normalized();  // (axial, radial)
    const std::uint32_t first = static_cast<std::uint32_t>(out.vertices.size());
    for (int i = 0; i <= segments; ++i) {
      const double th = 2.0 * kPi * i / segments;
      const double c = std::cos(th);
      const double s = std::sin(th);
      for (const Eigen::Vector2d& q : {a, b}) {
        MeshVertex v;
        v.p = centre + Eigen::Vector3d(q.x(), q.y() * c, q.y() * s);
        v.n = Eigen::Vector3d(n2.x(), n2.y() * c, n2.y() * s);
        v.surf = Eigen::Vector2d(q.x() + 2.0 * q.y(), th * rf);
        v.kind = kMeshRoller;
        v.owner = index;
        out.vertices.push_back(v);
      }
    }
    addGrid(out, first, segments + 1, 2);
  }
}

void appendFloor(const FloorPlane& floor, double x0, double x1, double y0, double y1, int nx, int ny,
                 Mesh& out) {
  if (!(x1 > x0) || !(y1 > y0)) return;
  nx = std::max(1, nx);
  ny = std::max(1, ny);
  const std::uint32_t first = static_cast<std::uint32_t>(out.vertices.size());
  for (int i = 0; i <= ny; ++i) {
    for (int j = 0; j <= nx; ++j) {
      MeshVertex v;
      const double x = x0 + (x1 - x0) * j / nx;
      const double y = y0 + (y1 - y0) * i / ny;
      v.p = Eigen::Vector3d(x, y, floor.z_m);
      v.n = Eigen::Vector3d::UnitZ();
      v.surf = Eigen::Vector2d(x, y);
      v.kind = kMeshFloor;
      out.vertices.push_back(v);
    }
  }
  addGrid(out, first, ny + 1, nx + 1);
}

}  // namespace billetmark::render::detail
