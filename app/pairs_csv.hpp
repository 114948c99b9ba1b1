#pragma once
// The calibration pairs CSV (reference/table3_printed.csv): '#' comments, a header
// k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm (p: manipulator frame, q: 3D camera frame; the
// unit suffix may be _mm or _m), one row per chalk point.

#include <string>
#include <vector>

#include "pipeline/calibration.hpp"

namespace billetmark::app {

/// Throws CliError naming the file, line and column of anything it cannot use.
std::vector<pipeline::PointPair> readPairsCsv(const std::string& path);

}  // namespace billetmark::app
