#include "pairs_csv.hpp"

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "cli_error.hpp"

namespace billetmark::app {

namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  const auto e = s.find_last_not_of(" \t\r");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(trim(cell));
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

}  // namespace

std::vector<pipeline::PointPair> readPairsCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw CliError(path + ": cannot open the pairs file");
  const char* coords[6] = {"p_x", "p_y", "p_z", "q_x", "q_y", "q_z"};
  std::map<std::string, int> column;  // coordinate name -> column
  double scale[6] = {0, 0, 0, 0, 0, 0};  // file unit -> metres
  int k_column = -1;
  std::size_t columns = 0;
  std::vector<pipeline::PointPair> pairs;
  std::string line;
  int lineno = 0;
  auto where = [&](int l) { return path + ":" + std::to_string(l) + ": "; };
  while (std::getline(in, line)) {
    ++lineno;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const std::vector<std::string> cells = splitCsv(t);
    if (columns == 0) {  // the header
      columns = cells.size();
      for (std::size_t i = 0; i < cells.size(); ++i) {
        const std::string& h = cells[i];
        if (h == "k") {
          k_column = static_cast<int>(i);
          continue;
        }
        bool known = false;
        for (int c = 0; c < 6; ++c) {
          const std::string base = coords[c];
          if (h == base + "_mm" || h == base + "_m") {
            column[base] = static_cast<int>(i);
            scale[c] = h == base + "_mm" ? 1e-3 : 1.0;
            known = true;
          }
        }
        if (!known) throw CliError(where(lineno) + "unknown column '" + h + "' (expected k, p_x_mm, ..., q_z_mm)");
      }
      for (int c = 0; c < 6; ++c)
        if (!column.count(coords[c]))
          throw CliError(where(lineno) + "missing column " + coords[c] + "_mm (the header names the unit: _mm or _m)");
      continue;
    }
    if (cells.size() != columns)
      throw CliError(where(lineno) + "expected " + std::to_string(columns) + " values, found " +
                     std::to_string(cells.size()));
    pipeline::PointPair pair;
    pair.id = static_cast<int>(pairs.size()) + 1;
    if (k_column >= 0) {
      try {
        std::size_t used = 0;
        pair.id = std::stoi(cells[static_cast<std::size_t>(k_column)], &used);
        if (used != cells[static_cast<std::size_t>(k_column)].size()) throw std::invalid_argument("k");
      } catch (const std::exception&) {
        throw CliError(where(lineno) + "k: '" + cells[static_cast<std::size_t>(k_column)] + "' is not an integer");
      }
    }
    double v[6];
    for (int c = 0; c < 6; ++c) {
      const std::string& cell = cells[static_cast<std::size_t>(column[coords[c]])];
      try {
        std::size_t used = 0;
        v[c] = std::stod(cell, &used);
        if (used != cell.size()) throw std::invalid_argument(cell);
      } catch (const std::exception&) {
        throw CliError(where(lineno) + coords[c] + ": '" + cell + "' is not a number");
      }
      if (!std::isfinite(v[c])) throw CliError(where(lineno) + coords[c] + ": not finite");
      v[c] *= scale[c];
    }
    pair.p_manip_m = Eigen::Vector3d(v[0], v[1], v[2]);
    pair.q_cam_m = Eigen::Vector3d(v[3], v[4], v[5]);
    for (const auto& other : pairs)
      if (other.id == pair.id) throw CliError(where(lineno) + "k = " + std::to_string(pair.id) + " appears twice");
    pairs.push_back(pair);
  }
  if (columns == 0) throw CliError(path + ": no header and no pairs");
  return pairs;
}

}  // namespace billetmark::app
