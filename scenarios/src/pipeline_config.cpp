#include "scenarios/pipeline_config.hpp"

#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

#include "yaml_util.hpp"

namespace billetmark::scenarios {

namespace {

constexpr double kMm = 1e-3;
constexpr double kDeg = 3.14159265358979323846 / 180.0;

/// One YAML key bound to a config field; `scale` converts the file's unit to SI.
struct Binding {
  const char* key;
  double* real = nullptr;
  int* integer = nullptr;
  double scale = 1.0;
};

std::vector<Binding> faceBindings(pipeline::FaceExtractionConfig& c) {
  return {
      {"crop_x_min_mm", &c.crop_x_min_m, nullptr, kMm},
      {"crop_x_max_mm", &c.crop_x_max_m, nullptr, kMm},
      {"crop_y_half_mm", &c.crop_y_half_m, nullptr, kMm},
      {"crop_z_min_mm", &c.crop_z_min_m, nullptr, kMm},
      {"crop_z_max_mm", &c.crop_z_max_m, nullptr, kMm},
      {"billet_width_mm", &c.billet_width_m, nullptr, kMm},
      {"corner_radius_mm", &c.corner_radius_m, nullptr, kMm},
      {"nominal_ridge_x_mm", &c.nominal_ridge_x_m, nullptr, kMm},
      {"nominal_ridge_z_mm", &c.nominal_ridge_z_m, nullptr, kMm},
      {"nominal_roll_deg", &c.nominal_roll_rad, nullptr, kDeg},
      {"normal_step_px", nullptr, &c.normal_step_px},
      {"max_depth_jump_mm", &c.max_depth_jump_m, nullptr, kMm},
      {"normal_neighbours", nullptr, &c.normal_neighbours},
      {"region_angle_deg", &c.region_angle_deg},
      {"paper_smoothness_deg", &c.paper_smoothness_deg},
      {"curvature_threshold", &c.curvature_threshold},
      {"region_neighbours", nullptr, &c.region_neighbours},
      {"min_region_points", nullptr, &c.min_region_points},
      {"ransac_distance_mm", &c.ransac_distance_m, nullptr, kMm},
      {"ransac_iterations", nullptr, &c.ransac_iterations},
      {"ransac_sample_points", nullptr, &c.ransac_sample_points},
      {"max_face_tilt_deg", &c.max_face_tilt_deg},
      {"max_face_angle_error_deg", &c.max_face_angle_error_deg},
      {"min_face_inliers", nullptr, &c.min_face_inliers},
      {"face_width_tolerance", &c.face_width_tolerance},
      {"edge_band_mm", &c.edge_band_m, nullptr, kMm},
      {"edge_max_gap_px", nullptr, &c.edge_max_gap_px},
      {"min_edge_rows", nullptr, &c.min_edge_rows},
      {"edge_quantile", &c.edge_quantile},
  };
}

std::vector<Binding> projectionBindings(pipeline::ProjectionConfig& c) {
  return {{"face_width_mm", &c.face_width_m, nullptr, kMm},
          {"outer_edge_inset_mm", &c.outer_edge_inset_m, nullptr, kMm},
          {"x2d_tolerance_mm", &c.x2d_tolerance_m, nullptr, kMm}};
}

void readBindings(const detail::Doc& doc, const YAML::Node& map, const std::string& path,
                  const std::vector<Binding>& bindings, std::vector<std::string> extra_keys) {
  std::vector<std::string> keys = std::move(extra_keys);
  for (const auto& b : bindings) keys.emplace_back(b.key);
  doc.onlyKeys(map, path, keys);
  for (const auto& b : bindings) {
    if (b.real) *b.real = doc.number(map, path, b.key, *b.real / b.scale) * b.scale;
    if (b.integer) *b.integer = doc.integer(map, path, b.key, *b.integer);
  }
}

/// The config field a key sets: the key in SI units (crop_x_min_mm -> crop_x_min_m,
/// nominal_roll_deg -> nominal_roll_rad), or the key itself.
std::string fieldOf(const Binding& b) {
  const std::string k = b.key;
  auto ends = [&](const char* suffix) {
    const std::string x = suffix;
    return k.size() > x.size() && k.compare(k.size() - x.size(), x.size(), x) == 0;
  };
  if (b.scale == kMm && ends("_mm")) return k.substr(0, k.size() - 1);
  if (b.scale == kDeg && ends("_deg")) return k.substr(0, k.size() - 3) + "rad";
  return k;
}

/// A config's validation message speaks of its fields: said in the file's keys, at the line of the
/// first key it names that the file sets (else at the section).
[[noreturn]] void validationError(const detail::Doc& doc, const YAML::Node& map, const std::string& section,
                                  const std::vector<Binding>& bindings, std::string why) {
  auto isWord = [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_'; };
  auto findWord = [&](const std::string& text, const std::string& w, std::size_t from) {
    for (std::size_t at = text.find(w, from); at != std::string::npos; at = text.find(w, at + 1)) {
      const bool left = at == 0 || !isWord(text[at - 1]);
      const bool right = at + w.size() >= text.size() || !isWord(text[at + w.size()]);
      if (left && right) return at;
    }
    return std::string::npos;
  };
  for (const auto& b : bindings) {
    const std::string field = fieldOf(b);
    if (field == b.key) continue;
    for (std::size_t at = findWord(why, field, 0); at != std::string::npos; at = findWord(why, field, at + 1))
      why.replace(at, field.size(), b.key);
  }
  std::size_t first = std::string::npos;
  const char* key = nullptr;
  for (const auto& b : bindings) {
    const std::size_t at = findWord(why, b.key, 0);
    if (at != std::string::npos && at < first && map[b.key].IsDefined()) {
      first = at;
      key = b.key;
    }
  }
  if (key) doc.error(map[key], section + "." + key, why);
  doc.error(map, section, why);
}

pipeline::ReferenceEdge edgeOf(const detail::Doc& doc, const YAML::Node& map, const char* key,
                               pipeline::ReferenceEdge fallback) {
  const std::string v = doc.text(map, "projection", key, pipeline::toString(fallback));
  if (v == "x_max") return pipeline::ReferenceEdge::kXMax;
  if (v == "x_min") return pipeline::ReferenceEdge::kXMin;
  doc.error(map[key], std::string("projection.") + key, "expected x_max or x_min, got '" + v + "'");
}

}  // namespace

RelocalizationConfig parseRelocalizationConfig(const std::string& yaml, const std::string& origin) {
  const detail::Doc doc = detail::Doc::parse(yaml, origin);
  const YAML::Node& root = doc.root();
  doc.onlyKeys(root, "", {"method", "face_extraction", "projection"});
  RelocalizationConfig cfg;
  const std::string method = doc.text(root, "", "method", "fast");
  if (method == "fast") {
    cfg.method = pipeline::FaceExtractionMethod::kFast;
  } else if (method == "paper") {
    cfg.method = pipeline::FaceExtractionMethod::kPaper;
  } else {
    doc.error(root["method"], "method", "expected fast or paper, got '" + method + "'");
  }
  if (const YAML::Node fe = root["face_extraction"]; fe.IsDefined()) {
    doc.requireMap(fe, "face_extraction");
    readBindings(doc, fe, "face_extraction", faceBindings(cfg.face_extraction), {"ransac_seed"});
    cfg.face_extraction.ransac_seed = static_cast<unsigned>(
        doc.integer(fe, "face_extraction", "ransac_seed", static_cast<int>(cfg.face_extraction.ransac_seed)));
    if (const std::string why = cfg.face_extraction.validate(); !why.empty())
      validationError(doc, fe, "face_extraction", faceBindings(cfg.face_extraction), why);
  }
  if (const YAML::Node pr = root["projection"]; pr.IsDefined()) {
    doc.requireMap(pr, "projection");
    readBindings(doc, pr, "projection", projectionBindings(cfg.projection), {"edge_a", "edge_b", "scale"});
    const std::string scale = doc.text(pr, "projection", "scale", pipeline::toString(cfg.projection.scale));
    if (!pipeline::parseProjectionScale(scale, cfg.projection.scale))
      doc.error(pr["scale"], "projection.scale", "expected nominal or measured, got '" + scale + "'");
    cfg.projection.edge_a = edgeOf(doc, pr, "edge_a", cfg.projection.edge_a);
    cfg.projection.edge_b = edgeOf(doc, pr, "edge_b", cfg.projection.edge_b);
    if (const std::string why = cfg.projection.validate(); !why.empty())
      validationError(doc, pr, "projection", projectionBindings(cfg.projection), why);
  }
  return cfg;
}

RelocalizationConfig loadRelocalizationConfig(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open the file");
  std::stringstream text;
  text << in.rdbuf();
  return parseRelocalizationConfig(text.str(), path);
}

std::string defaultRelocalizationConfigYaml() {
  RelocalizationConfig cfg;
  YAML::Emitter out;
  out.SetDoublePrecision(8);
  out << YAML::BeginMap << YAML::Key << "method" << YAML::Value << "fast";
  out << YAML::Key << "face_extraction" << YAML::Value << YAML::BeginMap;
  for (const auto& b : faceBindings(cfg.face_extraction)) {
    out << YAML::Key << b.key << YAML::Value;
    if (b.real) out << *b.real / b.scale;
    else out << *b.integer;
  }
  out << YAML::Key << "ransac_seed" << YAML::Value << cfg.face_extraction.ransac_seed;
  out << YAML::EndMap << YAML::Key << "projection" << YAML::Value << YAML::BeginMap;
  for (const auto& b : projectionBindings(cfg.projection))
    out << YAML::Key << b.key << YAML::Value << *b.real / b.scale;
  out << YAML::Key << "edge_a" << YAML::Value << pipeline::toString(cfg.projection.edge_a);
  out << YAML::Key << "edge_b" << YAML::Value << pipeline::toString(cfg.projection.edge_b);
  out << YAML::Key << "scale" << YAML::Value << pipeline::toString(cfg.projection.scale);
  out << YAML::EndMap << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

}  // namespace billetmark::scenarios
