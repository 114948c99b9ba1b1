#include "scenarios/calibration_file.hpp"

#include <yaml-cpp/yaml.h>

#include <Eigen/Dense>
#include <cmath>
#include <fstream>

#include "yaml_util.hpp"

namespace billetmark::scenarios {

namespace {
constexpr const char* kKind = "billetmark.calibration.cam3d_to_manip";
}

CalibrationFile loadCalibrationFile(const std::string& path, double rotation_tolerance) {
  const detail::Doc doc = detail::Doc::load(path);
  const YAML::Node& root = doc.root();
  doc.onlyKeys(root, "", {"kind", "version", "created_utc", "source", "pair_count", "used_pairs",
                          "R", "t_mm", "rms_mm", "residuals_mm", "outliers", "static_2d"});
  if (doc.text(root, "", "kind", "") != kKind)
    doc.error(root["kind"], "kind", std::string("expected '") + kKind + "'");
  CalibrationFile f;
  const YAML::Node R = root["R"];
  if (!R.IsSequence() || R.size() != 3) doc.error(R, "R", "expected 3 rows of 3 numbers");
  for (std::size_t i = 0; i < 3; ++i) {
    const YAML::Node row = R[i];
    if (!row.IsSequence() || row.size() != 3)
      doc.error(row, "R[" + std::to_string(i) + "]", "expected 3 numbers");
    for (std::size_t j = 0; j < 3; ++j) {
      try {
        f.T_manip_cam3d.R(static_cast<int>(i), static_cast<int>(j)) = row[j].as<double>();
      } catch (const YAML::Exception&) {
        doc.error(row[j], "R[" + std::to_string(i) + "][" + std::to_string(j) + "]",
                  "expected a number");
      }
    }
  }
  const Eigen::Matrix3d& Rm = f.T_manip_cam3d.R;
  if (!Rm.allFinite()) doc.error(R, "R", "must be finite");
  const double ortho = (Rm.transpose() * Rm - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (ortho > rotation_tolerance)
    doc.error(R, "R", "not a rotation: R^T R differs from I by " + std::to_string(ortho));
  if (Rm.determinant() < 0.0) doc.error(R, "R", "a reflection (det R < 0), not a rotation");
  // A printed R (the paper's has four decimals) is orthonormal only to ~1e-4; the rest of the
  // system inverts by transposing, so take the nearest rotation.
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(Rm, Eigen::ComputeFullU | Eigen::ComputeFullV);
  f.T_manip_cam3d.R = svd.matrixU() * svd.matrixV().transpose();
  const std::vector<double> t = doc.numbers(root, "", "t_mm", 3);
  f.T_manip_cam3d.t = Eigen::Vector3d(t[0], t[1], t[2]) * 1e-3;
  f.created_utc = doc.text(root, "", "created_utc", "");
  f.source = doc.text(root, "", "source", "");
  f.pair_count = doc.integer(root, "", "pair_count", 0);
  f.rms_m = doc.number(root, "", "rms_mm", 0.0) * 1e-3;
  if (root["used_pairs"].IsDefined()) {
    for (double id : doc.numbers(root, "", "used_pairs", 0)) f.used_ids.push_back(static_cast<int>(id));
  }
  if (root["residuals_mm"].IsDefined()) {
    for (double r : doc.numbers(root, "", "residuals_mm", 0)) f.residuals_m.push_back(r * 1e-3);
  }
  if (const YAML::Node o = root["outliers"]; o.IsDefined()) {
    if (!o.IsSequence()) doc.error(o, "outliers", "expected a list");
    for (std::size_t i = 0; i < o.size(); ++i) {
      const std::string p = "outliers[" + std::to_string(i) + "]";
      doc.requireMap(o[i], p);
      doc.onlyKeys(o[i], p, {"k", "residual_mm"});
      f.outliers.push_back({doc.integer(o[i], p, "k", 0), doc.number(o[i], p, "residual_mm") * 1e-3});
    }
  }
  if (const YAML::Node st = root["static_2d"]; st.IsDefined()) {
    doc.requireMap(st, "static_2d");
    doc.onlyKeys(st, "static_2d", {"source", "A", "B"});
    CalibrationFile::Static2d s2;
    s2.source = doc.text(st, "static_2d", "source", "");
    for (const char* face : {"A", "B"}) {
      const std::string p = std::string("static_2d.") + face;
      const YAML::Node n = st[face];
      if (!n.IsDefined()) doc.error(st, p, "missing: both faces are calibrated together");
      doc.requireMap(n, p);
      doc.onlyKeys(n, p, {"origin_mm", "direction", "rms_mm", "pairs"});
      CalibrationFile::StaticFace& sf = face[0] == 'A' ? s2.a : s2.b;
      const std::vector<double> o = doc.numbers(n, p, "origin_mm", 3);
      const std::vector<double> d = doc.numbers(n, p, "direction", 3);
      sf.origin_m = Eigen::Vector3d(o[0], o[1], o[2]) * 1e-3;
      sf.direction = Eigen::Vector3d(d[0], d[1], d[2]);
      if (!sf.origin_m.allFinite()) doc.error(n["origin_mm"], p + ".origin_mm", "must be finite");
      if (!sf.direction.allFinite() || !(sf.direction.norm() > 0.1) || !(sf.direction.norm() < 10.0))
        doc.error(n["direction"], p + ".direction",
                  "its length must lie between 0.1 and 10 (mm of M per mm of x_2d; a rigid face gives about 1)");
      sf.rms_m = doc.number(n, p, "rms_mm", 0.0) * 1e-3;
      sf.pairs = doc.integer(n, p, "pairs", 0);
    }
    f.static_2d = s2;
  }
  return f;
}

void saveCalibrationFile(const std::string& path, const CalibrationFile& f) {
  YAML::Emitter out;
  out.SetDoublePrecision(10);
  out << YAML::Comment("Billetmark calibration: p_manip = R p_cam3d + t (Eq. 7), millimetres");
  out << YAML::BeginMap;
  out << YAML::Key << "kind" << YAML::Value << kKind;
  out << YAML::Key << "version" << YAML::Value << 1;
  out << YAML::Key << "created_utc" << YAML::Value << f.created_utc;
  out << YAML::Key << "source" << YAML::Value << f.source;
  out << YAML::Key << "pair_count" << YAML::Value << f.pair_count;
  out << YAML::Key << "used_pairs" << YAML::Value << YAML::Flow << f.used_ids;
  out << YAML::Key << "R" << YAML::Value << YAML::BeginSeq;
  for (int i = 0; i < 3; ++i) {
    out << YAML::Flow << YAML::BeginSeq;
    for (int j = 0; j < 3; ++j) out << f.T_manip_cam3d.R(i, j);
    out << YAML::EndSeq;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "t_mm" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int i = 0; i < 3; ++i) out << f.T_manip_cam3d.t(i) * 1e3;
  out << YAML::EndSeq;
  out << YAML::Key << "rms_mm" << YAML::Value << f.rms_m * 1e3;
  out << YAML::Key << "residuals_mm" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (double r : f.residuals_m) out << r * 1e3;
  out << YAML::EndSeq;
  out << YAML::Key << "outliers" << YAML::Value << YAML::BeginSeq;
  for (const auto& o : f.outliers) {
    out << YAML::Flow << YAML::BeginMap << YAML::Key << "k" << YAML::Value << o.id << YAML::Key
        << "residual_mm" << YAML::Value << o.residual_m * 1e3 << YAML::EndMap;
  }
  out << YAML::EndSeq;
  if (f.static_2d) {
    out << YAML::Key << "static_2d" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "source" << YAML::Value << f.static_2d->source;
    for (const char* face : {"A", "B"}) {
      const CalibrationFile::StaticFace& sf = face[0] == 'A' ? f.static_2d->a : f.static_2d->b;
      out << YAML::Key << face << YAML::Value << YAML::BeginMap;
      out << YAML::Key << "origin_mm" << YAML::Value << YAML::Flow << YAML::BeginSeq;
      for (int i = 0; i < 3; ++i) out << sf.origin_m(i) * 1e3;
      out << YAML::EndSeq;
      out << YAML::Key << "direction" << YAML::Value << YAML::Flow << YAML::BeginSeq;
      for (int i = 0; i < 3; ++i) out << sf.direction(i);
      out << YAML::EndSeq;
      out << YAML::Key << "rms_mm" << YAML::Value << sf.rms_m * 1e3;
      out << YAML::Key << "pairs" << YAML::Value << sf.pairs;
      out << YAML::EndMap;
    }
    out << YAML::EndMap;
  }
  out << YAML::EndMap;
  std::ofstream file(path);
  if (!file) throw ConfigError(path + ": cannot write the calibration file");
  file << out.c_str() << "\n";
  if (!file) throw ConfigError(path + ": writing the calibration file failed");
}

}  // namespace billetmark::scenarios
