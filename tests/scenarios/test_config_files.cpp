// YAML files people touch: the calibration file round trip, relocalization parameters, depth
// intrinsics; bad input refused with the file, line and key.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "scenarios/calibration_file.hpp"
#include "scenarios/intrinsics_file.hpp"
#include "scenarios/pipeline_config.hpp"

namespace billetmark::scenarios {
namespace {

namespace fs = std::filesystem;

std::string tempPath(const std::string& name) {
  return (fs::temp_directory_path() / ("billetmark_test_" + name)).string();
}

void writeText(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

template <typename F>
std::string errorOf(F&& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return {};
}

TEST(CalibrationFile, RoundTrip) {
  CalibrationFile f;
  f.T_manip_cam3d.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  f.T_manip_cam3d.t = Eigen::Vector3d(0.1343108, -0.7836481, -0.0741692);
  f.created_utc = "2026-12-14T00:00:00Z";
  f.source = "pairs.csv";
  f.pair_count = 6;
  f.used_ids = {1, 2, 3, 4, 5};
  f.rms_m = 0.0096;
  f.residuals_m = {0.01, 0.008, 0.012, 0.009, 0.01};
  f.outliers = {{6, 0.1402}};
  const std::string path = tempPath("calib.yaml");
  saveCalibrationFile(path, f);
  const CalibrationFile g = loadCalibrationFile(path);
  EXPECT_TRUE(g.T_manip_cam3d.R.isApprox(f.T_manip_cam3d.R, 1e-9));
  EXPECT_TRUE(g.T_manip_cam3d.t.isApprox(f.T_manip_cam3d.t, 1e-9));
  EXPECT_EQ(g.used_ids, f.used_ids);
  EXPECT_EQ(g.pair_count, 6);
  ASSERT_EQ(g.outliers.size(), 1u);
  EXPECT_EQ(g.outliers[0].id, 6);
  EXPECT_NEAR(g.outliers[0].residual_m, 0.1402, 1e-9);
  EXPECT_NEAR(g.rms_m, 0.0096, 1e-12);
}

TEST(CalibrationFile, LoadsThePapersTransform) {
  // tests/data/paper_calibration.yaml is not in the calibration file format: it lacks `kind`.
  const std::string err = errorOf([] { loadCalibrationFile(BILLETMARK_TEST_DATA_DIR "/paper_calibration.yaml"); });
  EXPECT_NE(err.find("kind"), std::string::npos) << err;
  const std::string path = tempPath("paper_calib.yaml");
  writeText(path,
            "kind: billetmark.calibration.cam3d_to_manip\n"
            "R: [[0.9407, -0.0332, -0.3376], [0.0195, -0.9882, 0.1516], [-0.3387, -0.1492, -0.9290]]\n"
            "t_mm: [134.3108, -783.6481, -74.1692]\n");
  const CalibrationFile f = loadCalibrationFile(path);  // four printed decimals: within 1e-3
  EXPECT_NEAR(f.T_manip_cam3d.t.x(), 0.1343108, 1e-12);
}

TEST(CalibrationFile, RefusesBadFiles) {
  const std::string path = tempPath("bad_calib.yaml");
  const std::string head = "kind: billetmark.calibration.cam3d_to_manip\n";
  writeText(path, head + "R: [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\nt_mm: [0, 0, 0]\n");
  EXPECT_NE(errorOf([&] { loadCalibrationFile(path); }).find("reflection"), std::string::npos);
  writeText(path, head + "R: [[2, 0, 0], [0, 1, 0], [0, 0, 1]]\nt_mm: [0, 0, 0]\n");
  EXPECT_NE(errorOf([&] { loadCalibrationFile(path); }).find("not a rotation"), std::string::npos);
  writeText(path, head + "R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nt_mm: [0, 0]\n");
  const std::string e3 = errorOf([&] { loadCalibrationFile(path); });
  EXPECT_NE(e3.find(":3: t_mm"), std::string::npos) << e3;  // file:line: key
  writeText(path, head + "R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nt_mm: [0, 0, 0]\ncolour: red\n");
  EXPECT_NE(errorOf([&] { loadCalibrationFile(path); }).find("colour: unknown key"), std::string::npos);
  writeText(path, "R: [[1, 0\n");
  EXPECT_NE(errorOf([&] { loadCalibrationFile(path); }).find("not valid YAML"), std::string::npos);
  EXPECT_NE(errorOf([] { loadCalibrationFile("/nonexistent/calib.yaml"); }).find("cannot open"),
            std::string::npos);
}

TEST(CalibrationFile, KeepsTheStatic2dCalibration) {
  CalibrationFile f;
  f.T_manip_cam3d.t = Eigen::Vector3d(0.1, -0.7, -0.07);
  CalibrationFile::Static2d s;
  s.source = "mt_pairs.csv";
  s.a = {Eigen::Vector3d(-0.03, 0.0011, -0.77), Eigen::Vector3d(0.7071, 0.001, -0.7071), 0.00005, 4};
  s.b = {Eigen::Vector3d(-0.13, 0.0012, -0.83), Eigen::Vector3d(0.7071, -0.002, 0.7071), 0.00004, 5};
  f.static_2d = s;
  const std::string path = tempPath("calib_static.yaml");
  saveCalibrationFile(path, f);
  const CalibrationFile g = loadCalibrationFile(path);
  ASSERT_TRUE(g.static_2d.has_value());
  EXPECT_EQ(g.static_2d->source, "mt_pairs.csv");
  EXPECT_TRUE(g.static_2d->a.origin_m.isApprox(s.a.origin_m, 1e-9));
  EXPECT_TRUE(g.static_2d->a.direction.isApprox(s.a.direction, 1e-9));
  EXPECT_TRUE(g.static_2d->b.origin_m.isApprox(s.b.origin_m, 1e-9));
  EXPECT_TRUE(g.static_2d->b.direction.isApprox(s.b.direction, 1e-9));
  EXPECT_NEAR(g.static_2d->b.rms_m, 0.00004, 1e-12);
  EXPECT_EQ(g.static_2d->b.pairs, 5);
  // A file without the key has no static calibration.
  f.static_2d.reset();
  saveCalibrationFile(path, f);
  EXPECT_FALSE(loadCalibrationFile(path).static_2d.has_value());
}

TEST(CalibrationFile, RefusesABadStatic2dCalibration) {
  const std::string path = tempPath("bad_static.yaml");
  const std::string head =
      "kind: billetmark.calibration.cam3d_to_manip\nR: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nt_mm: [0, 0, 0]\n";
  const std::string a = "  A: {origin_mm: [0, 0, 0], direction: [1, 0, 0]}\n";
  writeText(path, head + "static_2d:\n" + a);
  const std::string e1 = errorOf([&] { loadCalibrationFile(path); });
  EXPECT_NE(e1.find("static_2d.B: missing"), std::string::npos) << e1;
  writeText(path, head + "static_2d:\n" + a + "  B: {origin_mm: [0, 0, 0], direction: [0, 0, 0]}\n");
  const std::string e2 = errorOf([&] { loadCalibrationFile(path); });
  EXPECT_NE(e2.find("static_2d.B.direction"), std::string::npos) << e2;
  writeText(path, head + "static_2d:\n" + a + "  B: {origin_mm: [0, .nan, 0], direction: [1, 0, 0]}\n");
  const std::string e3 = errorOf([&] { loadCalibrationFile(path); });
  EXPECT_NE(e3.find("static_2d.B.origin_mm"), std::string::npos) << e3;
  writeText(path, head + "static_2d:\n" + a + "  B: {origin_mm: [0, 0, 0], direction: [1, 0, 0], gain: 2}\n");
  const std::string e4 = errorOf([&] { loadCalibrationFile(path); });
  EXPECT_NE(e4.find("gain: unknown key"), std::string::npos) << e4;
}

TEST(RelocalizationConfig, DefaultsRoundTripAndOverrides) {
  const RelocalizationConfig d = parseRelocalizationConfig(defaultRelocalizationConfigYaml(), "defaults");
  const pipeline::FaceExtractionConfig def;
  EXPECT_DOUBLE_EQ(d.face_extraction.crop_y_half_m, def.crop_y_half_m);
  EXPECT_DOUBLE_EQ(d.face_extraction.ransac_distance_m, def.ransac_distance_m);
  EXPECT_EQ(d.face_extraction.normal_step_px, def.normal_step_px);
  const RelocalizationConfig c = parseRelocalizationConfig(
      "method: paper\nface_extraction:\n  ransac_distance_mm: 0.8\n  nominal_roll_deg: 2\n"
      "projection:\n  edge_b: x_min\n  face_width_mm: 130\n", "site.yaml");
  EXPECT_EQ(c.method, pipeline::FaceExtractionMethod::kPaper);
  EXPECT_NEAR(c.face_extraction.ransac_distance_m, 0.0008, 1e-15);
  EXPECT_NEAR(c.face_extraction.nominal_roll_rad, 2.0 * 3.14159265358979323846 / 180.0, 1e-15);
  EXPECT_EQ(c.projection.edge_b, pipeline::ReferenceEdge::kXMin);
  EXPECT_EQ(c.projection.edge_a, pipeline::ReferenceEdge::kXMax);
  EXPECT_NEAR(c.projection.face_width_m, 0.130, 1e-15);
}

TEST(RelocalizationConfig, RefusesBadInputByKeyAndLine) {
  auto err = [](const std::string& y) { return errorOf([&] { parseRelocalizationConfig(y, "site.yaml"); }); };
  EXPECT_NE(err("method: quick\n").find("site.yaml:1: method"), std::string::npos);
  EXPECT_NE(err("face_extraction:\n  ransac_distance_mm: abc\n").find("site.yaml:2: face_extraction.ransac_distance_mm: expected a number"), std::string::npos);
  EXPECT_NE(err("face_extraction:\n  cropp_y_half_mm: 3\n").find("face_extraction.cropp_y_half_mm: unknown key"), std::string::npos);
  EXPECT_NE(err("face_extraction:\n  crop_z_min_mm: 900\n").find("crop_z_min_m"), std::string::npos);
  EXPECT_NE(err("projection:\n  edge_a: left\n").find("projection.edge_a"), std::string::npos);
  EXPECT_NE(err("- 1\n- 2\n").find("mapping"), std::string::npos);
}

TEST(DepthIntrinsicsFile, RoundTripAndRefusal) {
  DepthIntrinsicsFile f;
  f.intrinsics = {1400.0, 1401.0, 959.5, 599.5};
  f.width = 1920;
  f.height = 1200;
  f.depth_scale_m = 1e-4;
  const std::string path = tempPath("intr.yaml");
  saveDepthIntrinsicsFile(path, f);
  const DepthIntrinsicsFile g = loadDepthIntrinsicsFile(path);
  EXPECT_DOUBLE_EQ(g.intrinsics.fy_px, 1401.0);
  EXPECT_EQ(g.width, 1920);
  EXPECT_NEAR(g.depth_scale_m, 1e-4, 1e-15);
  writeText(path, "fx_px: 0\nfy_px: 1\ncx_px: 1\ncy_px: 1\n");
  EXPECT_NE(errorOf([&] { loadDepthIntrinsicsFile(path); }).find("fx_px"), std::string::npos);
}

}  // namespace
}  // namespace billetmark::scenarios
