#pragma once
// The calibration file that `billetmark calibrate` writes and the rest of the system loads:
// the 3D camera -> manipulator transform (Eq. 7) with how it was obtained, and optionally the
// static 2D-camera -> manipulator calibration that mode `none` and the fallback of a late 3D
// result use (key `static_2d`). Units in the file: mm.

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/calibration.hpp"
#include "scenarios/config_error.hpp"

namespace billetmark::scenarios {

struct CalibrationFile {
  pipeline::RigidTransform T_manip_cam3d;  ///< p_manip = R p_cam3d + t (metres inside)
  std::string created_utc;                 ///< ISO 8601
  std::string source;                      ///< the pairs file it was solved from
  int pair_count = 0;                      ///< pairs in the source
  std::vector<int> used_ids;               ///< pairs the transform was solved on
  double rms_m = 0.0;
  std::vector<double> residuals_m;         ///< per used pair
  struct Outlier {
    int id = 0;
    double residual_m = 0.0;
  };
  std::vector<Outlier> outliers;           ///< flagged pairs (leave-one-out residual)

  /// Static 2D calibration of one face: p_M = origin + x_2d * direction.
  struct StaticFace {
    Eigen::Vector3d origin_m = Eigen::Vector3d::Zero();
    Eigen::Vector3d direction = Eigen::Vector3d::UnitX();  ///< mm of M per mm of x_2d
    double rms_m = 0.0;
    int pairs = 0;
  };
  struct Static2d {
    std::string source;  ///< the static pairs file it was fitted on
    StaticFace a, b;
  };
  std::optional<Static2d> static_2d;       ///< absent: no static 2D calibration
};

/// Reads and checks a calibration file (R orthonormal with det +1 to `rotation_tolerance`).
/// Throws ConfigError naming file, line and key.
CalibrationFile loadCalibrationFile(const std::string& path, double rotation_tolerance = 1e-3);

/// Writes the file; throws ConfigError when it cannot be written.
void saveCalibrationFile(const std::string& path, const CalibrationFile& file);

}  // namespace billetmark::scenarios
