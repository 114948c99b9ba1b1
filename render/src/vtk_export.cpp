// The only file that includes VTK.
#include "render/vtk_export.hpp"

#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkDoubleArray.h>
#include <vtkFloatArray.h>
#include <vtkInformation.h>
#include <vtkIntArray.h>
#include <vtkMultiBlockDataSet.h>
#include <vtkNew.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkSmartPointer.h>
#include <vtkUnsignedCharArray.h>
#include <vtkXMLMultiBlockDataWriter.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <system_error>
#include <string>

#include "render/billet_surface.hpp"
#include "scene_mesh.hpp"

namespace billetmark::render {
namespace {

vtkSmartPointer<vtkPolyData> meshPolyData(const detail::Mesh& m, bool billet_arrays) {
  auto poly = vtkSmartPointer<vtkPolyData>::New();
  vtkNew<vtkPoints> points;
  points->SetDataTypeToDouble();
  points->SetNumberOfPoints(static_cast<vtkIdType>(m.vertices.size()));
  vtkNew<vtkFloatArray> normals;
  normals->SetName("normal");
  normals->SetNumberOfComponents(3);
  normals->SetNumberOfTuples(static_cast<vtkIdType>(m.vertices.size()));
  vtkNew<vtkIntArray> region;
  region->SetName("region");
  vtkNew<vtkDoubleArray> perimeter;
  perimeter->SetName("perimeter_m");
  vtkNew<vtkDoubleArray> along;
  along->SetName("along_m");
  for (std::size_t i = 0; i < m.vertices.size(); ++i) {
    const detail::MeshVertex& v = m.vertices[i];
    points->SetPoint(static_cast<vtkIdType>(i), v.p.x(), v.p.y(), v.p.z());
    normals->SetTuple3(static_cast<vtkIdType>(i), v.n.x(), v.n.y(), v.n.z());
    if (billet_arrays) {
      region->InsertNextValue(static_cast<int>(v.kind));
      perimeter->InsertNextValue(v.surf.x());
      along->InsertNextValue(v.surf.y());
    }
  }
  vtkNew<vtkCellArray> tris;
  for (std::size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    const vtkIdType ids[3] = {m.indices[t], m.indices[t + 1], m.indices[t + 2]};
    tris->InsertNextCell(3, ids);
  }
  poly->SetPoints(points);
  poly->SetPolys(tris);
  poly->GetPointData()->SetNormals(normals);
  if (billet_arrays) {
    poly->GetPointData()->AddArray(region);
    poly->GetPointData()->AddArray(perimeter);
    poly->GetPointData()->AddArray(along);
  }
  return poly;
}

void addBlock(vtkMultiBlockDataSet* mb, vtkDataObject* data, const std::string& name) {
  const unsigned int i = mb->GetNumberOfBlocks();
  mb->SetBlock(i, data);
  mb->GetMetaData(i)->Set(vtkCompositeDataSet::NAME(), name.c_str());
}

}  // namespace

std::string writeVtkScene(const std::string& vtm_path, const SceneState& scene,
                          const std::vector<const DepthCapture*>& clouds,
                          const std::vector<VtkCameraMarker>& cameras, const VtkExportOptions& options) {
  if (vtm_path.size() < 5 || vtm_path.substr(vtm_path.size() - 4) != ".vtm") {
    return "vtm_path must end in .vtm";
  }
  if (const std::string p = scene.validate(); !p.empty()) return "invalid scene: " + p;
  if (!(options.billet_ring_spacing_m > 0.0) || !(options.billet_across_step_m > 0.0) ||
      options.cloud_stride < 1) {
    return "options: billet_ring_spacing_m and billet_across_step_m must be > 0, cloud_stride >= 1";
  }
  vtkNew<vtkMultiBlockDataSet> mb;

  detail::BilletTessellation tess;
  tess.ring_step_m = options.billet_ring_spacing_m;
  tess.across_step_m = options.billet_across_step_m;
  tess.corner_segments = 6;
  for (std::size_t i = 0; i < scene.billets.size(); ++i) {
    detail::Mesh m;
    detail::appendBillet(scene.billets[i], static_cast<std::uint32_t>(i), 0.0,
                         scene.billets[i].geometry.length_m, tess, m);
    addBlock(mb, meshPolyData(m, true), "billet_" + std::to_string(i));
  }
  {
    detail::Mesh m;
    for (std::size_t i = 0; i < scene.rollers.size(); ++i) {
      detail::appendRoller(scene.rollers[i], static_cast<std::uint32_t>(i), 64, m);
    }
    addBlock(mb, meshPolyData(m, false), "rollers");
  }
  if (scene.floor.enabled) {
    // The floor under the billets and rollers, not its whole extent.
    double x0 = -1.0, x1 = 1.0, y0 = -1.0, y1 = 1.0;
    bool any = false;
    auto grow = [&](const Eigen::Vector3d& p) {
      if (!any) {
        x0 = x1 = p.x();
        y0 = y1 = p.y();
        any = true;
      }
      x0 = std::min(x0, p.x());
      x1 = std::max(x1, p.x());
      y0 = std::min(y0, p.y());
      y1 = std::max(y1, p.y());
    };
    for (const BilletInstance& b : scene.billets) {
      grow(detail::billetAxisWorld(b, 0.0));
      grow(detail::billetAxisWorld(b, b.geometry.length_m));
    }
    for (const RollerGeometry& r : scene.rollers) grow(Eigen::Vector3d(r.centre_x_m, r.y_m, r.z_m));
    detail::Mesh m;
    detail::appendFloor(scene.floor, x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0, 1, 1, m);
    addBlock(mb, meshPolyData(m, false), "floor");
  }
  {
    auto poly = vtkSmartPointer<vtkPolyData>::New();
    vtkNew<vtkPoints> pts;
    pts->SetDataTypeToDouble();
    vtkNew<vtkCellArray> lines;
    vtkNew<vtkIntArray> billet;
    billet->SetName("billet");
    vtkNew<vtkIntArray> id;
    id->SetName("flaw_id");
    vtkNew<vtkIntArray> face;
    face->SetName("face");
    vtkNew<vtkDoubleArray> width;
    width->SetName("width_m");
    for (std::size_t i = 0; i < scene.billets.size(); ++i) {
      const BilletInstance& b = scene.billets[i];
      for (const sim::FlawLine& f : b.flaws) {
        const double p = perimeterOf(b.geometry, f.face, f.across_m);
        const int n = std::max(2, static_cast<int>(std::ceil(f.length_m / 0.01)) + 1);
        lines->InsertNextCell(n);
        for (int k = 0; k < n; ++k) {
          const double a = f.start_m + f.length_m * k / (n - 1);
          Eigen::Vector3d nrm;
          const Eigen::Vector3d w = detail::billetPointWorld(b, p, a, &nrm) + 2e-4 * nrm;
          lines->InsertCellPoint(pts->InsertNextPoint(w.x(), w.y(), w.z()));
        }
        billet->InsertNextValue(static_cast<int>(i));
        id->InsertNextValue(f.id);
        face->InsertNextValue(static_cast<int>(f.face));
        width->InsertNextValue(f.width_m);
      }
    }
    poly->SetPoints(pts);
    poly->SetLines(lines);
    poly->GetCellData()->AddArray(billet);
    poly->GetCellData()->AddArray(id);
    poly->GetCellData()->AddArray(face);
    poly->GetCellData()->AddArray(width);
    addBlock(mb, poly, "flaw_lines");
  }
  {
    auto poly = vtkSmartPointer<vtkPolyData>::New();
    vtkNew<vtkPoints> pts;
    pts->SetDataTypeToDouble();
    vtkNew<vtkCellArray> lines;
    vtkNew<vtkIntArray> billet;
    billet->SetName("billet");
    vtkNew<vtkIntArray> id;
    id->SetName("flaw_id");
    vtkNew<vtkDoubleArray> width;
    width->SetName("width_m");
    for (std::size_t i = 0; i < scene.billets.size(); ++i) {
      const BilletInstance& b = scene.billets[i];
      for (const sim::ChalkStroke& c : b.chalk) {
        // A dot (one contact point) becomes a zero-length segment: lines need two points.
        const std::size_t n = std::max<std::size_t>(2, c.points.size());
        lines->InsertNextCell(static_cast<int>(n));
        for (std::size_t k = 0; k < n; ++k) {
          const Eigen::Vector3d w = b.T_world_billet * c.points[std::min(k, c.points.size() - 1)];
          lines->InsertCellPoint(pts->InsertNextPoint(w.x(), w.y(), w.z()));
        }
        billet->InsertNextValue(static_cast<int>(i));
        id->InsertNextValue(c.flaw_id);
        width->InsertNextValue(c.width_m);
      }
    }
    poly->SetPoints(pts);
    poly->SetLines(lines);
    poly->GetCellData()->AddArray(billet);
    poly->GetCellData()->AddArray(id);
    poly->GetCellData()->AddArray(width);
    addBlock(mb, poly, "chalk");
  }
  for (std::size_t j = 0; j < clouds.size(); ++j) {
    const DepthCapture* c = clouds[j];
    if (c == nullptr || !c->error.empty()) return "clouds[" + std::to_string(j) + "] is empty or failed";
    const int W = c->intrinsics.width;
    const int H = c->intrinsics.height;
    if (c->depth_z16.size() != static_cast<std::size_t>(W) * H) {
      return "clouds[" + std::to_string(j) + "]: depth size does not match the intrinsics";
    }
    auto poly = vtkSmartPointer<vtkPolyData>::New();
    vtkNew<vtkPoints> pts;
    vtkNew<vtkCellArray> verts;
    vtkNew<vtkUnsignedCharArray> inten;
    inten->SetName("intensity");
    vtkNew<vtkFloatArray> depth;
    depth->SetName("depth_m");
    vtkNew<vtkUnsignedCharArray> effects;
    effects->SetName("effects");
    const bool has_i = c->intensity.size() == c->depth_z16.size();
    const bool has_e = c->effects.size() == c->depth_z16.size();
    for (int v = 0; v < H; v += options.cloud_stride) {
      for (int u = 0; u < W; u += options.cloud_stride) {
        Eigen::Vector3d pc;
        if (!c->pointAt(u, v, pc)) continue;
        const Eigen::Vector3d w = c->T_world_camera * pc;
        const std::size_t i = static_cast<std::size_t>(v) * W + u;
        const vtkIdType id = pts->InsertNextPoint(w.x(), w.y(), w.z());
        verts->InsertNextCell(1, &id);
        inten->InsertNextValue(has_i ? c->intensity[i] : 0);
        depth->InsertNextValue(static_cast<float>(pc.z()));
        effects->InsertNextValue(has_e ? c->effects[i] : 0);
      }
    }
    poly->SetPoints(pts);
    poly->SetVerts(verts);
    poly->GetPointData()->AddArray(inten);
    poly->GetPointData()->AddArray(depth);
    poly->GetPointData()->AddArray(effects);
    addBlock(mb, poly, "cloud_" + std::to_string(j));
  }
  for (const VtkCameraMarker& cm : cameras) {
    auto poly = vtkSmartPointer<vtkPolyData>::New();
    vtkNew<vtkPoints> pts;
    vtkNew<vtkCellArray> lines;
    const sim::CameraIntrinsics& k = cm.intrinsics;
    const Eigen::Vector3d o = cm.T_world_camera.translation();
    const vtkIdType io = pts->InsertNextPoint(o.x(), o.y(), o.z());
    vtkIdType corner[4];
    const double us[4] = {-0.5, k.width - 0.5, k.width - 0.5, -0.5};
    const double vs[4] = {-0.5, -0.5, k.height - 0.5, k.height - 0.5};
    for (int q = 0; q < 4; ++q) {
      const Eigen::Vector3d pc((us[q] - k.cx_px) / k.fx_px * cm.range_m,
                               (vs[q] - k.cy_px) / k.fy_px * cm.range_m, cm.range_m);
      const Eigen::Vector3d w = cm.T_world_camera * pc;
      corner[q] = pts->InsertNextPoint(w.x(), w.y(), w.z());
      const vtkIdType edge[2] = {io, corner[q]};
      lines->InsertNextCell(2, edge);
    }
    for (int q = 0; q < 4; ++q) {
      const vtkIdType edge[2] = {corner[q], corner[(q + 1) % 4]};
      lines->InsertNextCell(2, edge);
    }
    poly->SetPoints(pts);
    poly->SetLines(lines);
    addBlock(mb, poly, "camera_" + cm.name);
  }

  vtkNew<vtkXMLMultiBlockDataWriter> writer;
  writer->SetFileName(vtm_path.c_str());
  writer->SetInputData(mb);
  writer->SetDataModeToBinary();
  if (writer->Write() != 1 || writer->GetErrorCode() != 0) return "VTK: could not write " + vtm_path;
  // The writer does not always report a folder it could not make: check the result.
  std::error_code ec;
  if (!std::filesystem::is_regular_file(vtm_path, ec) || std::filesystem::file_size(vtm_path, ec) == 0) {
    return "VTK: could not write " + vtm_path;
  }
  return "";
}

}  // namespace billetmark::render
