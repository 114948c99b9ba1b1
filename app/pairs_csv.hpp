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

/// The static 2D calibration's pairs CSV: a header k,face,x2d_mm,p_x_mm,p_y_mm,p_z_mm (k
/// optional, face A or B, the unit suffix _mm or _m), one row per mark: its x_2d on the face as
/// the detector measures it, and the manipulator's contact point where it made the mark.
std::vector<pipeline::StaticPair> readMtPairsCsv(const std::string& path);

/// Both files as readPairsCsv and readMtPairsCsv read them, in mm to the nanometre. Throw
/// CliError when the file cannot be written.
void writePairsCsv(const std::string& path, const std::vector<pipeline::PointPair>& pairs, const std::string& comment);
void writeMtPairsCsv(const std::string& path, const std::vector<pipeline::StaticPair>& pairs, const std::string& comment);

}  // namespace billetmark::app
