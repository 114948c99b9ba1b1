#include "scenarios/intrinsics_file.hpp"

#include <yaml-cpp/yaml.h>

#include <fstream>

#include "yaml_util.hpp"

namespace billetmark::scenarios {

DepthIntrinsicsFile loadDepthIntrinsicsFile(const std::string& path) {
  const detail::Doc doc = detail::Doc::load(path);
  const YAML::Node& root = doc.root();
  doc.onlyKeys(root, "", {"fx_px", "fy_px", "cx_px", "cy_px", "depth_scale_mm", "width", "height"});
  DepthIntrinsicsFile f;
  f.intrinsics.fx_px = doc.number(root, "", "fx_px");
  f.intrinsics.fy_px = doc.number(root, "", "fy_px");
  f.intrinsics.cx_px = doc.number(root, "", "cx_px");
  f.intrinsics.cy_px = doc.number(root, "", "cy_px");
  f.depth_scale_m = doc.number(root, "", "depth_scale_mm", 0.1) * 1e-3;
  f.width = doc.integer(root, "", "width", 0);
  f.height = doc.integer(root, "", "height", 0);
  if (const std::string why = f.intrinsics.validate(); !why.empty()) doc.error(root, "intrinsics", why);
  if (!(f.depth_scale_m > 0.0)) doc.error(root["depth_scale_mm"], "depth_scale_mm", "must be > 0");
  if (f.width < 0 || f.height < 0) doc.error(root, "width/height", "must be >= 0");
  return f;
}

void saveDepthIntrinsicsFile(const std::string& path, const DepthIntrinsicsFile& f) {
  YAML::Emitter out;
  out.SetDoublePrecision(12);
  out << YAML::Comment("Billetmark depth image intrinsics (pinhole, pixels; depth in mm per count)");
  out << YAML::BeginMap;
  out << YAML::Key << "width" << YAML::Value << f.width;
  out << YAML::Key << "height" << YAML::Value << f.height;
  out << YAML::Key << "fx_px" << YAML::Value << f.intrinsics.fx_px;
  out << YAML::Key << "fy_px" << YAML::Value << f.intrinsics.fy_px;
  out << YAML::Key << "cx_px" << YAML::Value << f.intrinsics.cx_px;
  out << YAML::Key << "cy_px" << YAML::Value << f.intrinsics.cy_px;
  out << YAML::Key << "depth_scale_mm" << YAML::Value << f.depth_scale_m * 1e3;
  out << YAML::EndMap;
  std::ofstream file(path);
  if (!file) throw ConfigError(path + ": cannot write the intrinsics file");
  file << out.c_str() << "\n";
}

}  // namespace billetmark::scenarios
