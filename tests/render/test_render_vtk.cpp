// The VTK scene reads back with the expected blocks.
#include <gtest/gtest.h>

#include <vtkCompositeDataSet.h>
#include <vtkInformation.h>
#include <vtkMultiBlockDataSet.h>
#include <vtkPointData.h>
#include <vtkPolyData.h>
#include <vtkSmartPointer.h>
#include <vtkXMLMultiBlockDataReader.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include "render/renderer.hpp"
#include "render/vtk_export.hpp"
#include "render_test_support.hpp"

namespace billetmark::render {
namespace {

TEST(VtkExport, SceneReadsBackWithItsBlocks) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "billetmark_test_render_vtk";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const SceneState scene = testing::lineScene();
  Renderer r;
  DepthCameraConfig d = withoutDepthEffects(defaultDepthCamera(testing::sampleLine()));
  d.intrinsics = sim::resampledIntrinsics(d.intrinsics, 480, 300);
  const DepthCapture cap = r.render(scene, d, 1);
  ASSERT_EQ(cap.error, "");
  VtkExportOptions opt;
  opt.cloud_stride = 2;
  const std::string path = (dir / "scene.vtm").string();
  ASSERT_EQ(writeVtkScene(path, scene, {&cap}, {{"C3", d.T_world_camera, d.intrinsics, 0.3}}, opt), "");

  vtkNew<vtkXMLMultiBlockDataReader> reader;
  reader->SetFileName(path.c_str());
  reader->Update();
  vtkMultiBlockDataSet* mb = vtkMultiBlockDataSet::SafeDownCast(reader->GetOutput());
  ASSERT_NE(mb, nullptr);
  std::map<std::string, vtkPolyData*> blocks;
  for (unsigned int i = 0; i < mb->GetNumberOfBlocks(); ++i) {
    const char* name = mb->GetMetaData(i)->Get(vtkCompositeDataSet::NAME());
    ASSERT_NE(name, nullptr);
    blocks[name] = vtkPolyData::SafeDownCast(mb->GetBlock(i));
  }
  for (const char* name : {"billet_0", "rollers", "floor", "flaw_lines", "chalk", "cloud_0", "camera_C3"}) {
    ASSERT_TRUE(blocks.count(name)) << name;
    ASSERT_NE(blocks[name], nullptr) << name;
  }
  EXPECT_GT(blocks["billet_0"]->GetNumberOfPolys(), 1000);
  EXPECT_GT(blocks["rollers"]->GetNumberOfPolys(), 100);
  EXPECT_EQ(blocks["flaw_lines"]->GetNumberOfLines(), static_cast<vtkIdType>(scene.billets[0].flaws.size()));
  EXPECT_EQ(blocks["chalk"]->GetNumberOfLines(), static_cast<vtkIdType>(scene.billets[0].chalk.size()));
  EXPECT_EQ(blocks["camera_C3"]->GetNumberOfLines(), 8);
  // The cloud: every valid pixel of the stride-2 grid, in W (the billet's ridge near Z = 0.198).
  vtkIdType valid = 0;
  for (int v = 0; v < d.intrinsics.height; v += 2) {
    for (int u = 0; u < d.intrinsics.width; u += 2) valid += std::isnan(cap.depthAt(u, v)) ? 0 : 1;
  }
  vtkPolyData* cloud = blocks["cloud_0"];
  EXPECT_EQ(cloud->GetNumberOfPoints(), valid);
  ASSERT_NE(cloud->GetPointData()->GetArray("intensity"), nullptr);
  ASSERT_NE(cloud->GetPointData()->GetArray("depth_m"), nullptr);
  double bounds[6];
  cloud->GetBounds(bounds);
  EXPECT_LT(bounds[4], 0.0);    // floor points
  EXPECT_GT(bounds[5], 0.15);   // the ridge
  EXPECT_LT(bounds[5], 0.25);
  std::filesystem::remove_all(dir);
}

TEST(VtkExport, RefusesBadPaths) {
  const SceneState scene = testing::lineScene();
  EXPECT_NE(writeVtkScene("/tmp/no_extension", scene), "");
  // A folder that cannot be made: its parent is a file.
  const std::filesystem::path file = std::filesystem::temp_directory_path() / "billetmark_test_render_vtk_file";
  { std::ofstream(file.string()) << "x"; }
  EXPECT_NE(writeVtkScene((file / "x" / "scene.vtm").string(), scene), "");
  std::filesystem::remove(file);
}

}  // namespace
}  // namespace billetmark::render
