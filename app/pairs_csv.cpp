#include "pairs_csv.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <utility>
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

/// A pairs file: '#' comments, a header naming the columns, then rows of as many cells.
struct CsvTable {
  std::string path;
  int header_line = 0;
  std::vector<std::string> header;
  struct Row {
    int line = 0;
    std::vector<std::string> cells;
  };
  std::vector<Row> rows;

  std::string where(int line) const { return path + ":" + std::to_string(line) + ": "; }

  /// Column `name`, or -1.
  int column(const std::string& name) const {
    for (std::size_t i = 0; i < header.size(); ++i)
      if (header[i] == name) return static_cast<int>(i);
    return -1;
  }
  /// Column `base`_mm or `base`_m and its factor to metres; refused by name when it is missing.
  std::pair<int, double> lengthColumn(const std::string& base) const {
    if (const int c = column(base + "_mm"); c >= 0) return {c, 1e-3};
    if (const int c = column(base + "_m"); c >= 0) return {c, 1.0};
    throw CliError(where(header_line) + "missing column " + base + "_mm (the header names the unit: _mm or _m)");
  }
  /// Every header cell must be one of `known` (a length column by its base: x2d for x2d_mm).
  void onlyColumns(const std::vector<std::string>& known, const std::string& expected) const {
    for (const std::string& h : header) {
      bool ok = false;
      for (const std::string& k : known) ok = ok || h == k || h == k + "_mm" || h == k + "_m";
      if (!ok) throw CliError(where(header_line) + "unknown column '" + h + "' (expected " + expected + ")");
    }
  }
};

CsvTable readCsv(const std::string& path, const std::string& what) {
  std::ifstream in(path);
  if (!in) throw CliError(path + ": cannot open the " + what);
  CsvTable t;
  t.path = path;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    const std::string s = trim(line);
    if (s.empty() || s[0] == '#') continue;
    std::vector<std::string> cells = splitCsv(s);
    if (t.header.empty()) {
      t.header = std::move(cells);
      t.header_line = lineno;
      continue;
    }
    if (cells.size() != t.header.size())
      throw CliError(t.where(lineno) + "expected " + std::to_string(t.header.size()) + " values, found " +
                     std::to_string(cells.size()));
    t.rows.push_back({lineno, std::move(cells)});
  }
  if (t.header.empty()) throw CliError(path + ": no header and no pairs");
  return t;
}

double cellNumber(const std::string& cell, const std::string& where, const std::string& name) {
  double v = 0;
  try {
    std::size_t used = 0;
    v = std::stod(cell, &used);
    if (used != cell.size()) throw std::invalid_argument(cell);
  } catch (const std::exception&) {
    throw CliError(where + name + ": '" + cell + "' is not a number");
  }
  if (!std::isfinite(v)) throw CliError(where + name + ": not finite");
  return v;
}

/// The row's id: column k when there is one, else its place among the rows (from 1). Ids must
/// not repeat.
int rowId(const CsvTable& t, std::size_t row, std::vector<int>& seen) {
  int id = static_cast<int>(row) + 1;
  const CsvTable::Row& r = t.rows[row];
  if (const int k = t.column("k"); k >= 0) {
    const std::string& cell = r.cells[static_cast<std::size_t>(k)];
    try {
      std::size_t used = 0;
      id = std::stoi(cell, &used);
      if (used != cell.size()) throw std::invalid_argument("k");
    } catch (const std::exception&) {
      throw CliError(t.where(r.line) + "k: '" + cell + "' is not an integer");
    }
  }
  for (int other : seen)
    if (other == id) throw CliError(t.where(r.line) + "k = " + std::to_string(id) + " appears twice");
  seen.push_back(id);
  return id;
}

/// The point of `base` (p or q): columns base_x, base_y, base_z in the row, in metres.
Eigen::Vector3d rowPoint(const CsvTable& t, const CsvTable::Row& r, const std::string& base) {
  Eigen::Vector3d v;
  const char* axes[3] = {"_x", "_y", "_z"};
  for (int i = 0; i < 3; ++i) {
    const auto [c, scale] = t.lengthColumn(base + axes[i]);
    v(i) = cellNumber(r.cells[static_cast<std::size_t>(c)], t.where(r.line), base + axes[i]) * scale;
  }
  return v;
}

}  // namespace

std::vector<pipeline::PointPair> readPairsCsv(const std::string& path) {
  const CsvTable t = readCsv(path, "pairs file");
  t.onlyColumns({"k", "p_x", "p_y", "p_z", "q_x", "q_y", "q_z"}, "k, p_x_mm, ..., q_z_mm");
  for (const char* c : {"p_x", "p_y", "p_z", "q_x", "q_y", "q_z"}) t.lengthColumn(c);
  std::vector<pipeline::PointPair> pairs;
  std::vector<int> ids;
  for (std::size_t i = 0; i < t.rows.size(); ++i) {
    pipeline::PointPair pair;
    pair.id = rowId(t, i, ids);
    pair.p_manip_m = rowPoint(t, t.rows[i], "p");
    pair.q_cam_m = rowPoint(t, t.rows[i], "q");
    pairs.push_back(pair);
  }
  return pairs;
}

std::vector<pipeline::StaticPair> readMtPairsCsv(const std::string& path) {
  const CsvTable t = readCsv(path, "static pairs file");
  t.onlyColumns({"k", "face", "x2d", "p_x", "p_y", "p_z"}, "k, face, x2d_mm, p_x_mm, p_y_mm, p_z_mm");
  const int face_column = t.column("face");
  if (face_column < 0) throw CliError(t.where(t.header_line) + "missing column face (A or B)");
  const auto [x_column, x_scale] = t.lengthColumn("x2d");
  for (const char* c : {"p_x", "p_y", "p_z"}) t.lengthColumn(c);
  std::vector<pipeline::StaticPair> pairs;
  std::vector<int> ids;
  for (std::size_t i = 0; i < t.rows.size(); ++i) {
    const CsvTable::Row& r = t.rows[i];
    pipeline::StaticPair pair;
    pair.id = rowId(t, i, ids);
    const std::string& f = r.cells[static_cast<std::size_t>(face_column)];
    if (f == "A" || f == "a") {
      pair.face = pipeline::Face::kA;
    } else if (f == "B" || f == "b") {
      pair.face = pipeline::Face::kB;
    } else {
      throw CliError(t.where(r.line) + "face: '" + f + "' is not A or B");
    }
    pair.x2d_m = cellNumber(r.cells[static_cast<std::size_t>(x_column)], t.where(r.line), "x2d") * x_scale;
    pair.p_manip_m = rowPoint(t, r, "p");
    pairs.push_back(pair);
  }
  return pairs;
}

namespace {

void writeText(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  if (!out) throw CliError(path + ": cannot write");
  out << text;
  if (!out) throw CliError(path + ": writing failed");
}

std::string mm(double m) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6f", m * 1e3);
  return buf;
}

std::string commentLines(const std::string& comment) {
  std::string out;
  std::istringstream in(comment);
  std::string l;
  while (std::getline(in, l)) out += "# " + l + "\n";
  return out;
}

}  // namespace

void writePairsCsv(const std::string& path, const std::vector<pipeline::PointPair>& pairs, const std::string& comment) {
  std::string t = commentLines(comment) + "k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm\n";
  for (const auto& p : pairs) {
    t += std::to_string(p.id) + "," + mm(p.p_manip_m.x()) + "," + mm(p.p_manip_m.y()) + "," + mm(p.p_manip_m.z()) +
         "," + mm(p.q_cam_m.x()) + "," + mm(p.q_cam_m.y()) + "," + mm(p.q_cam_m.z()) + "\n";
  }
  writeText(path, t);
}

void writeMtPairsCsv(const std::string& path, const std::vector<pipeline::StaticPair>& pairs, const std::string& comment) {
  std::string t = commentLines(comment) + "k,face,x2d_mm,p_x_mm,p_y_mm,p_z_mm\n";
  for (const auto& p : pairs) {
    t += std::to_string(p.id) + "," + (p.face == pipeline::Face::kA ? "A" : "B") + "," + mm(p.x2d_m) + "," +
         mm(p.p_manip_m.x()) + "," + mm(p.p_manip_m.y()) + "," + mm(p.p_manip_m.z()) + "\n";
  }
  writeText(path, t);
}

}  // namespace billetmark::app
