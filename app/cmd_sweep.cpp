// billetmark sweep / merge: deviation and coverage against one scenario parameter for each
// relocalization mode, over the cores of one machine or spread over many with --shard i/N.
//
// The work is a fixed list of units (value, mode, trial), numbered the same on every machine.
// Each unit's trial has a seed of its own (the scenario's seed and the trial's index: the same
// for every value and mode, so that they are compared on the same billets). A shard runs the
// units whose number is i - 1 modulo N and writes their rows (units.csv) and its manifest
// (shard.json); `merge` checks that the shards belong to one sweep and cover it exactly once,
// and then writes what the sweep on one machine writes. The tables and plots are always made
// from units.csv as written, so one machine and a merge give the same files.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "cli_checks.hpp"
#include "cli_error.hpp"
#include "commands.hpp"
#include "calibration_codec.hpp"
#include "process_pool.hpp"
#include "run_support.hpp"
#include "scenarios/config_error.hpp"
#include "scenarios/scenario.hpp"

namespace billetmark::app {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct SweepOptions {
  std::string scenario;
  std::vector<std::string> sets;
  std::string param;
  std::string values;
  std::string modes = "none,fused";
  int trials = 0;
  int jobs = 0;
  std::string shard = "1/1";
  std::string out_dir;
};

/// What defines a sweep: two shards belong to the same one only if all of this agrees.
struct SweepPlan {
  std::string scenario_file;
  std::string fingerprint;  ///< of the scenario's text, the overrides, param, values, modes, trials
  std::vector<std::string> sets;  ///< the overrides (--set), in order
  std::string param;
  std::vector<std::string> values;
  std::vector<std::string> modes;
  int trials = 0;
  int shard = 1, shards = 1;
  int units() const { return static_cast<int>(values.size() * modes.size()) * trials; }
  // Unit u: value u / (modes * trials), mode (u / trials) % modes, trial u % trials.
  int valueOf(int u) const { return u / (static_cast<int>(modes.size()) * trials); }
  int modeOf(int u) const { return (u / trials) % static_cast<int>(modes.size()); }
  int trialOf(int u) const { return u % trials; }
  bool mine(int u) const { return u % shards == shard - 1; }
};

std::vector<std::string> splitList(const std::string& s, const char* what) {
  std::vector<std::string> out;
  std::string cur;
  std::istringstream in(s);
  while (std::getline(in, cur, ',')) {
    const auto b = cur.find_first_not_of(" \t"), e = cur.find_last_not_of(" \t");
    if (b == std::string::npos) throw CliError(std::string(what) + ": empty item in '" + s + "'");
    out.push_back(cur.substr(b, e - b + 1));
  }
  if (out.empty()) throw CliError(std::string(what) + ": give at least one, comma-separated");
  std::set<std::string> seen;
  for (const auto& v : out)
    if (!seen.insert(v).second) throw CliError(std::string(what) + ": '" + v + "' is given twice");
  return out;
}

std::string fnv1a(const std::string& text) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  std::ostringstream s;
  s << std::hex << std::setw(16) << std::setfill('0') << h;
  return s.str();
}

std::string readText(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw CliError("cannot read " + p.string());
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// One row of units.csv: one flaw of one trial, or one trial that failed (status not "ok").
struct Row {
  int unit = 0;
  int value_index = 0;
  std::string value, mode;
  int trial = 0;
  std::uint64_t seed = 0;
  std::string status = "ok";  ///< ok, "no flaws" (a trial without any), or "error: ..."
  int flaw_id = 0;
  std::string face, outcome, reason, branch;
  int detected = 0;
  double mean_dev_mm = kNaN, max_dev_mm = kNaN, covered = 0.0;
  int fully = 0;
  int false_detections = 0;  ///< of the whole trial (on each of its rows)
  bool failed() const { return status.rfind("error", 0) == 0; }  ///< the trial did not run to its end
  double wall_s = 0.0;
  /// The twin's audit of the signed deviation, one value per budgetTerms() (NaN: none).
  std::vector<double> budget_mm = std::vector<double>(budgetTerms().size(), kNaN);
};

constexpr size_t kFixedColumns = 19;

const std::string& rowHeader() {
  static const std::string h = [] {
    std::string s =
        "unit,value_index,value,mode,trial,seed,status,flaw_id,face,detected,outcome,reason,fusion_branch,"
        "mean_abs_dev_mm,max_abs_dev_mm,covered_fraction,fully_covered,trial_false_detections,trial_wall_s";
    for (const BudgetTerm& t : budgetTerms()) s += std::string(",budget_") + t.name + "_mm";
    return s;
  }();
  return h;
}

std::string num(double v, int digits = 4) {
  if (!std::isfinite(v)) return "";
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

/// One row of units.csv, without its line end.
std::string rowLine(const Row& r) {
  std::ostringstream out;
  out << r.unit << "," << r.value_index << "," << csvText(r.value) << "," << r.mode << "," << r.trial << ","
      << r.seed << "," << csvText(r.status) << "," << r.flaw_id << "," << r.face << "," << r.detected << ","
      << r.outcome << "," << csvText(r.reason) << "," << r.branch << "," << num(r.mean_dev_mm) << "," << num(r.max_dev_mm) << ","
      << num(r.covered) << "," << r.fully << "," << r.false_detections << "," << num(r.wall_s, 3);
  for (double b : r.budget_mm) out << "," << num(b);
  return out.str();
}

void writeRows(const fs::path& path, const std::vector<Row>& rows) {
  std::ofstream out(path);
  if (!out) throw CliError("cannot write " + path.string());
  out << rowHeader() << "\n";
  for (const Row& r : rows) out << rowLine(r) << "\n";
  if (!out) throw CliError("cannot write " + path.string());
}

/// A row of units.csv; `where` (file:line) names it in the error when it is malformed.
Row parseRowLine(const std::string& line, const std::string& where) {
  const size_t columns = kFixedColumns + budgetTerms().size();
  std::vector<std::string> c;
  std::string cell;
  std::istringstream ls(line);
  while (std::getline(ls, cell, ',')) c.push_back(cell);
  if (!line.empty() && line.back() == ',') c.emplace_back();
  if (c.size() != columns) throw CliError(where + ": expected " + std::to_string(columns) + " columns");
  try {
    Row r;
    r.unit = std::stoi(c[0]);
    r.value_index = std::stoi(c[1]);
    r.value = c[2];
    r.mode = c[3];
    r.trial = std::stoi(c[4]);
    r.seed = std::stoull(c[5]);
    r.status = c[6];
    r.flaw_id = std::stoi(c[7]);
    r.face = c[8];
    r.detected = std::stoi(c[9]);
    r.outcome = c[10];
    r.reason = c[11];
    r.branch = c[12];
    r.mean_dev_mm = c[13].empty() ? kNaN : std::stod(c[13]);
    r.max_dev_mm = c[14].empty() ? kNaN : std::stod(c[14]);
    r.covered = std::stod(c[15]);
    r.fully = std::stoi(c[16]);
    r.false_detections = std::stoi(c[17]);
    r.wall_s = std::stod(c[18]);
    for (size_t k = 0; k < r.budget_mm.size(); ++k) {
      const std::string& b = c[kFixedColumns + k];
      r.budget_mm[k] = b.empty() ? kNaN : std::stod(b);
    }
    return r;
  } catch (const std::exception&) {
    throw CliError(where + ": malformed row");
  }
}

std::vector<Row> readRows(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw CliError("cannot read " + path.string());
  std::string line;
  if (!std::getline(in, line) || line != rowHeader())
    throw CliError(path.string() + ": not a sweep's units.csv (header differs)");
  std::vector<Row> rows;
  int lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    rows.push_back(parseRowLine(line, path.string() + ":" + std::to_string(lineno)));
  }
  return rows;
}

/// A unit's rows on their way from its worker process: the lines of units.csv (what the tables
/// are made from, so nothing the sweep writes differs from rows kept in memory).
std::string encodeRows(const std::vector<Row>& rows) {
  std::string out;
  for (const Row& r : rows) out += rowLine(r) + "\n";
  return out;
}

std::vector<Row> decodeRows(const std::string& text) {
  std::vector<Row> rows;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) rows.push_back(parseRowLine(line, "a worker's result"));
  if (rows.empty()) throw CliError("a worker's result holds no row");
  return rows;
}



Json planJson(const SweepPlan& p, int units_done) {
  return {{"scenario_file", p.scenario_file}, {"sets", p.sets}, {"fingerprint", p.fingerprint}, {"param", p.param},
          {"values", p.values},   {"modes", p.modes},      {"trials", p.trials},
          {"shard", p.shard},     {"shards", p.shards},    {"units_total", p.units()},
          {"units_done", units_done}};
}

SweepPlan planFromJson(const Json& j, const std::string& where) {
  try {
    SweepPlan p;
    p.scenario_file = j.at("scenario_file").get<std::string>();
    p.fingerprint = j.at("fingerprint").get<std::string>();
    p.sets = j.value("sets", std::vector<std::string>{});  // manifests of earlier builds have none
    p.param = j.at("param").get<std::string>();
    p.values = j.at("values").get<std::vector<std::string>>();
    p.modes = j.at("modes").get<std::vector<std::string>>();
    p.trials = j.at("trials").get<int>();
    p.shard = j.at("shard").get<int>();
    p.shards = j.at("shards").get<int>();
    if (p.trials < 1 || p.values.empty() || p.modes.empty() || p.shards < 1 || p.shard < 1 || p.shard > p.shards)
      throw CliError(where + ": inconsistent manifest");
    return p;
  } catch (const Json::exception& e) {
    throw CliError(where + ": not a sweep manifest (" + std::string(e.what()) + ")");
  }
}

struct Cell {  // one (value, mode)
  int trials = 0, failed = 0, flaws = 0, detected = 0, marked = 0, fallback = 0, unmarked = 0, fully = 0,
      false_det = 0;
  std::vector<double> devs;
  double max_dev = kNaN;
  std::map<std::string, int> branches;
};

bool numeric(const std::string& s, double& v) {
  try {
    size_t n = 0;
    v = std::stod(s, &n);
    return n == s.size() && std::isfinite(v);
  } catch (const std::exception&) {
    return false;
  }
}

/// sweep.csv, sweep.json and the plots, from the rows alone; false when there was nothing to
/// plot.
bool writeTables(const fs::path& dir, const SweepPlan& plan, const std::vector<Row>& rows) {
  const size_t nv = plan.values.size(), nm = plan.modes.size();
  std::vector<Cell> cells(nv * nm);
  std::set<int> seen_units;
  for (const Row& r : rows) {
    const int mi = static_cast<int>(std::find(plan.modes.begin(), plan.modes.end(), r.mode) - plan.modes.begin());
    if (r.value_index < 0 || static_cast<size_t>(r.value_index) >= nv || static_cast<size_t>(mi) >= nm) {
      throw CliError("units.csv: row of unit " + std::to_string(r.unit) + " is outside the sweep");
    }
    Cell& c = cells[static_cast<size_t>(r.value_index) * nm + static_cast<size_t>(mi)];
    if (seen_units.insert(r.unit).second) {
      ++c.trials;
      c.false_det += r.false_detections;
      if (r.failed()) ++c.failed;
    }
    if (r.status != "ok") continue;
    ++c.flaws;
    c.detected += r.detected;
    if (r.outcome == "marked") ++c.marked;
    if (r.outcome == "marked_fallback") ++c.fallback;
    if (r.outcome == "unmarked") ++c.unmarked;
    c.fully += r.fully;
    if (std::isfinite(r.mean_dev_mm)) c.devs.push_back(r.mean_dev_mm);
    if (std::isfinite(r.max_dev_mm)) c.max_dev = std::isfinite(c.max_dev) ? std::max(c.max_dev, r.max_dev_mm) : r.max_dev_mm;
    if (!r.branch.empty()) ++c.branches[r.branch];
  }
  auto mean = [](const std::vector<double>& v) {
    if (v.empty()) return kNaN;
    double s = 0;
    for (double d : v) s += d;
    return s / v.size();
  };
  std::ofstream csv(dir / "sweep.csv");
  csv << "param,value,mode,trials,failed_trials,flaws,detected,marked,marked_fallback,unmarked,fully_covered,"
         "fully_covered_fraction,mean_dev_mm,p95_dev_mm,max_dev_mm,false_detections\n";
  Json cj = Json::array();
  for (size_t v = 0; v < nv; ++v) {
    for (size_t m = 0; m < nm; ++m) {
      const Cell& c = cells[v * nm + m];
      const double frac = c.flaws ? static_cast<double>(c.fully) / c.flaws : kNaN;
      csv << plan.param << "," << csvText(plan.values[v]) << "," << plan.modes[m] << "," << c.trials << ","
          << c.failed << "," << c.flaws << "," << c.detected << "," << c.marked << "," << c.fallback << ","
          << c.unmarked << "," << c.fully << "," << num(frac) << "," << num(mean(c.devs)) << ","
          << num(quantile(c.devs, 0.95)) << "," << num(c.max_dev) << "," << c.false_det << "\n";
      auto jn = [](double x) { return std::isfinite(x) ? Json(rounded(x, 1e-4)) : Json(nullptr); };
      Json br = Json::object();
      for (const auto& [k, n] : c.branches) br[k] = n;
      cj.push_back({{"value", plan.values[v]}, {"mode", plan.modes[m]}, {"trials", c.trials},
                    {"failed_trials", c.failed}, {"flaws", c.flaws}, {"detected", c.detected},
                    {"marked", c.marked}, {"marked_fallback", c.fallback}, {"unmarked", c.unmarked},
                    {"fully_covered", c.fully}, {"fully_covered_fraction", jn(frac)},
                    {"mean_dev_mm", jn(mean(c.devs))}, {"p95_dev_mm", jn(quantile(c.devs, 0.95))},
                    {"max_dev_mm", jn(c.max_dev)}, {"false_detections", c.false_det},
                    {"fusion_branches", br}});
    }
  }
  Json sj = planJson(plan, static_cast<int>(seen_units.size()));
  sj.erase("shard");
  sj.erase("shards");
  sj["cells"] = cj;
  std::ofstream(dir / "sweep.json") << sj.dump(2) << "\n";

  // Plots: x is the value where every value is a number, else the values in order as labels.
  std::vector<double> xs(nv);
  bool all_numeric = true;
  for (size_t v = 0; v < nv; ++v) all_numeric = numeric(plan.values[v], xs[v]) && all_numeric;
  if (!all_numeric)
    for (size_t v = 0; v < nv; ++v) xs[v] = static_cast<double>(v);
  for (size_t m = 0; m < nm; ++m) {
    std::ofstream dat(dir / ("sweep_" + plan.modes[m] + ".dat"));
    dat << "# x value_index mean_dev_mm p95_dev_mm max_dev_mm fully_covered_fraction\n";
    for (size_t v = 0; v < nv; ++v) {
      const Cell& c = cells[v * nm + m];
      auto g = [](double x) { return std::isfinite(x) ? num(x) : std::string("NaN"); };
      dat << xs[v] << " " << v << " " << g(mean(c.devs)) << " " << g(quantile(c.devs, 0.95)) << " " << g(c.max_dev)
          << " " << g(c.flaws ? static_cast<double>(c.fully) / c.flaws : kNaN) << "\n";
    }
  }
  bool any_dev = false, any_cov = false;
  for (const Cell& c : cells) {
    any_dev = any_dev || !c.devs.empty();
    any_cov = any_cov || c.flaws > 0;
  }
  if (!any_dev || !any_cov) {
    std::cerr << "sweep: no flaw was " << (any_cov ? "chalked" : "in any trial")
              << ": the tables are written, the plots are not\n";
    return false;
  }
  const char* colors[] = {"#aa0000", "#003399", "#228833", "#aa6600", "#663399"};
  for (const std::string term : {"png", "svg"}) {
    const fs::path gp = dir / ("sweep_" + term + ".gp");
    std::ofstream g(gp);
    g << (term == "png" ? "set terminal pngcairo noenhanced size 1400,600 font 'Sans,12'\n"
                        : "set terminal svg noenhanced size 1400,600 font 'Sans,12'\n")
      << "set output '" << (dir / ("sweep." + term)).string() << "'\n"
      << "set grid\nset key below horizontal height 1.5\nset xlabel '" << plan.param << "'\n";
    if (!all_numeric) {
      g << "set xtics (";
      for (size_t v = 0; v < nv; ++v) g << (v ? ", " : "") << "'" << csvText(plan.values[v]) << "' " << v;
      g << ")\nset xrange [-0.5:" << nv - 0.5 << "]\n";
    } else {
      g << "set offsets graph 0.03, graph 0.03, 0, 0\n";
    }
    g << "set multiplot layout 1,2 title 'Sweep of " << plan.param << ", " << plan.trials
      << " trial(s) per value and mode, same seeds'\n"
      << "set title 'Centre-line deviation |d| per flaw'\nset ylabel '|d| (mm)'\nset yrange [0:*]\nplot ";
    for (size_t m = 0; m < nm; ++m) {
      const std::string f = (dir / ("sweep_" + plan.modes[m] + ".dat")).string();
      g << (m ? ", " : "") << "'" << f << "' using 1:4 with linespoints pt 7 lw 2 lc rgb '" << colors[m % 5]
        << "' title '" << plan.modes[m] << ": p95', '" << f << "' using 1:3 with linespoints pt 6 dt 2 lc rgb '"
        << colors[m % 5] << "' title '" << plan.modes[m] << ": mean'";
    }
    g << "\nset title 'Flaws fully covered by the chalk'\nset ylabel 'fraction'\nset yrange [0:1.05]\nplot ";
    for (size_t m = 0; m < nm; ++m) {
      const std::string f = (dir / ("sweep_" + plan.modes[m] + ".dat")).string();
      g << (m ? ", " : "") << "'" << f << "' using 1:6 with linespoints pt 7 lw 2 lc rgb '" << colors[m % 5]
        << "' title '" << plan.modes[m] << "'";
    }
    g << "\nunset multiplot\n";
    g.close();
    gnuplot(gp.string());
  }
  return true;
}

SweepPlan makePlan(const SweepOptions& o, const scenarios::Scenario& sc) {
  SweepPlan p;
  p.scenario_file = fs::absolute(o.scenario).lexically_normal().string();
  p.sets = o.sets;
  p.param = o.param;
  p.values = splitList(o.values, "--values");
  p.modes = splitList(o.modes, "--modes");
  p.trials = o.trials > 0 ? o.trials : sc.trials;
  const auto slash = o.shard.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument("no slash");
    size_t n1 = 0, n2 = 0;
    p.shard = std::stoi(o.shard.substr(0, slash), &n1);
    p.shards = std::stoi(o.shard.substr(slash + 1), &n2);
    if (n1 != slash || n2 != o.shard.size() - slash - 1) throw std::invalid_argument("trailing");
  } catch (const std::exception&) {
    throw CliError("--shard: expected i/N (1 <= i <= N), got '" + o.shard + "'");
  }
  if (p.shards < 1 || p.shard < 1 || p.shard > p.shards)
    throw CliError("--shard: expected i/N with 1 <= i <= N, got '" + o.shard + "'");
  std::ostringstream f;
  f << readText(o.scenario) << "\n--set";
  for (const auto& s : o.sets) f << " " << s;
  f << "\n--param " << p.param << "\n--values";
  for (const auto& v : p.values) f << " " << v;
  f << "\n--modes";
  for (const auto& m : p.modes) f << " " << m;
  f << "\n--trials " << p.trials << "\n";
  p.fingerprint = fnv1a(f.str());
  return p;
}

void printTable(const fs::path& dir) {
  std::ifstream in(dir / "sweep.csv");
  std::string line;
  std::getline(in, line);
  std::cout << std::left << std::setw(14) << "value" << std::setw(12) << "mode" << std::setw(9) << "flaws"
            << std::setw(11) << "mean (mm)" << std::setw(10) << "p95 (mm)" << std::setw(10) << "max (mm)"
            << "fully covered\n";
  while (std::getline(in, line)) {
    std::vector<std::string> c;
    std::string cell;
    std::istringstream ls(line);
    while (std::getline(ls, cell, ',')) c.push_back(cell);
    c.resize(16);
    std::cout << std::left << std::setw(14) << c[1] << std::setw(12) << c[2] << std::setw(9) << c[5]
              << std::setw(11) << (c[12].empty() ? "-" : c[12]) << std::setw(10) << (c[13].empty() ? "-" : c[13])
              << std::setw(10) << (c[14].empty() ? "-" : c[14]) << c[10] << "/" << c[5]
              << (c[4] != "0" ? "  (" + c[4] + " trial(s) failed)" : "") << "\n";
  }
}

int sweepCommand(const SweepOptions& o) {
  if (o.param == "mode") throw CliError("--param mode: give the modes with --modes");
  for (const auto& s : o.sets)
    if (s.rfind(o.param + "=", 0) == 0) throw CliError("--param " + o.param + " is also given with --set");
  const scenarios::Scenario base_sc = scenarios::loadScenario(o.scenario, o.sets);
  const SweepPlan plan = makePlan(o, base_sc);
  for (const auto& m : plan.modes) {
    line::RelocMode rm;
    if (!line::parseRelocMode(m, rm)) throw CliError("--modes: unknown mode '" + m + "' (none, projection, descriptor, fused, line)");
  }
  // Every value is checked before anything runs: an unknown key or a bad value is refused now.
  std::vector<TrialSpec> specs;
  std::vector<scenarios::Scenario> scs;
  for (const auto& v : plan.values) {
    std::vector<std::string> sets = o.sets;
    sets.push_back(plan.param + "=" + v);
    scenarios::Scenario sc;
    try {
      sc = scenarios::loadScenario(o.scenario, sets);
    } catch (const scenarios::ConfigError& e) {
      // The other overrides were checked above: this is --param's key or this value. Say so by
      // the options the user gave.
      const std::string m = e.what(), pre = "--set " + plan.param + ": ";
      if (m.rfind(pre, 0) != 0) throw;
      const std::string why = m.substr(pre.size());
      if (why == "unknown key") throw CliError("--param " + plan.param + ": unknown key");
      throw CliError("--param " + plan.param + ", --values " + v + ": " + why);
    }
    TrialSpec spec = scenarioTrialSpec(sc);
    const std::string err = spec.validate();
    if (!err.empty()) throw CliError(plan.param + "=" + v + ": " + err);
    scs.push_back(std::move(sc));
    specs.push_back(std::move(spec));
  }
  const fs::path dir(o.out_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create " + dir.string() + ": " + ec.message());

  std::vector<int> units;
  std::set<int> needed_values;
  for (int u = 0; u < plan.units(); ++u) {
    if (!plan.mine(u)) continue;
    units.push_back(u);
    needed_values.insert(plan.valueOf(u));
  }
  const int workers = workerProcesses(o.jobs, static_cast<int>(units.size()));
  std::cerr << "sweep: " << plan.param << " over " << plan.values.size() << " value(s), " << plan.modes.size()
            << " mode(s), " << plan.trials << " trial(s) each: " << units.size() << " of " << plan.units()
            << " trials in shard " << plan.shard << "/" << plan.shards << ", " << workers << " at a time (worker processes)\n";

  // The calibration of Section 6.1 in the twin, once per value (a value may move the line), in
  // worker processes as the trials are: this process never renders, so it can fork the trials'
  // workers afterwards with the calibrations in their memory.
  const std::vector<int> vals(needed_values.begin(), needed_values.end());
  Progress progress(static_cast<int>(vals.size() + units.size()));
  int done = 0;
  const std::vector<CalibrationOutcome> cal_list = runInProcesses<CalibrationOutcome>(
      static_cast<int>(vals.size()), workerProcesses(o.jobs, static_cast<int>(vals.size())),
      [&](int k) {
        const int v = vals[static_cast<size_t>(k)];
        const auto& sc = scs[static_cast<size_t>(v)];
        return calibrateInTwin(specs[static_cast<size_t>(v)].line, specs[static_cast<size_t>(v)].controller.chalk_offset_m,
                               sc.seed, scenarioCalibration(sc));
      },
      encodeCalibration, decodeCalibration,
      [&](int k, const CalibrationOutcome&) {
        progress.update(++done, "calibration, " + plan.param + "=" + plan.values[static_cast<size_t>(vals[static_cast<size_t>(k)])]);
      },
      rasterizeInCallingThread,
      [&](int, const std::string& message) {
        CalibrationOutcome c;
        c.error = "calibration: " + message;
        return c;
      });
  std::map<int, const CalibrationOutcome*> cal;
  for (size_t k = 0; k < vals.size(); ++k) cal[vals[k]] = &cal_list[k];

  // A unit's row before its trial runs (and all there is of a trial that failed).
  auto baseRow = [&](int k) {
    const int u = units[static_cast<size_t>(k)];
    const int v = plan.valueOf(u), t = plan.trialOf(u);
    Row base;
    base.unit = u;
    base.value_index = v;
    base.value = plan.values[static_cast<size_t>(v)];
    base.mode = plan.modes[static_cast<size_t>(plan.modeOf(u))];
    base.trial = t;
    base.seed = scs[static_cast<size_t>(v)].seed * 1000 + static_cast<std::uint64_t>(t);
    return base;
  };
  const std::vector<std::vector<Row>> per_unit = runInProcesses<std::vector<Row>>(
      static_cast<int>(units.size()), workers,
      [&](int k) {
        Row base = baseRow(k);
        TrialSpec spec = specs[static_cast<size_t>(base.value_index)];
        line::parseRelocMode(base.mode, spec.controller.mode);
        const std::uint64_t seed = base.seed;
        const int v = base.value_index;
        std::vector<Row> rows;
        const TrialResult r = runTrial(spec, *cal.at(v), seed);
        base.wall_s = r.wall_s;
        base.false_detections = static_cast<int>(r.false_detections.size());
        if (!r.error.empty()) {
          base.status = "error: " + r.error;
          rows.push_back(base);
          return rows;
        }
        if (r.flaws.empty()) {  // a scenario without flaws: the trial still counts
          base.status = "no flaws";
          rows.push_back(base);
          return rows;
        }
        for (const FlawResult& f : r.flaws) {
          Row row = base;
          row.flaw_id = f.truth.id;
          row.face = sim::toString(f.truth.face);
          row.detected = f.record ? 1 : 0;
          row.outcome = f.outcome;
          row.reason = f.reason;
          row.branch = f.record ? f.record->fusion_branch : std::string();
          row.mean_dev_mm = std::isfinite(f.deviation.mean_abs_dev_m) ? f.deviation.mean_abs_dev_m * 1e3 : kNaN;
          row.max_dev_mm = f.deviation.samples_with_chalk ? f.deviation.max_abs_dev_m * 1e3 : kNaN;
          row.covered = f.deviation.covered_fraction;
          row.fully = f.deviation.fully_covered ? 1 : 0;
          if (f.budget) {
            for (size_t j = 0; j < budgetTerms().size(); ++j) row.budget_mm[j] = (*f.budget).*(budgetTerms()[j].mm);
          }
          rows.push_back(std::move(row));
        }
        return rows;
      },
      encodeRows, decodeRows,
      [&](int k, const std::vector<Row>& rows) {
        const Row& r = rows.front();
        if (r.failed()) std::cerr << "\nsweep: trial " << r.trial << " of " << plan.param << "=" << r.value
                                        << " (" << r.mode << ") failed: " << r.status << "\n";
        progress.update(++done, plan.param + "=" + r.value + " " + r.mode + " trial " + std::to_string(r.trial));
        (void)k;
      },
      rasterizeInCallingThread,
      [&](int k, const std::string& message) {  // the trial threw, or its process died
        Row r = baseRow(k);
        r.status = "error: " + message;
        return std::vector<Row>{r};
      });
  std::vector<Row> rows;
  int failed = 0;
  for (const auto& ur : per_unit) {
    failed += ur.front().failed() ? 1 : 0;
    rows.insert(rows.end(), ur.begin(), ur.end());
  }
  writeRows(dir / "units.csv", rows);
  std::ofstream(dir / "shard.json") << planJson(plan, static_cast<int>(units.size())).dump(2) << "\n";
  if (plan.shards == 1) {
    const bool plotted = writeTables(dir, plan, readRows(dir / "units.csv"));
    printTable(dir);
    std::cout << "sweep: " << (dir / "sweep.csv").string()
              << (plotted ? ", " + (dir / "sweep.png").string() + " (and .svg, " : " (and ")
              << "sweep.json, units.csv)\n";
  } else {
    std::cout << "sweep: shard " << plan.shard << "/" << plan.shards << " wrote " << units.size()
              << " trial(s) to " << (dir / "units.csv").string() << "; when every shard is done: billetmark merge --out DIR "
              << "SHARD_DIR...\n";
  }
  if (failed > 0) {
    std::cerr << "billetmark: " << failed << " trial(s) failed (status in units.csv)\n";
    return 4;
  }
  return 0;
}

struct MergeOptions {
  std::vector<std::string> shard_dirs;
  std::string out_dir;
};

int mergeCommand(const MergeOptions& o) {
  std::vector<SweepPlan> plans;
  std::vector<Row> rows;
  for (const auto& d : o.shard_dirs) {
    const fs::path manifest = fs::path(d) / "shard.json";
    Json j;
    try {
      j = Json::parse(readText(manifest));
    } catch (const Json::exception& e) {
      throw CliError(manifest.string() + ": not JSON (" + std::string(e.what()) + ")");
    }
    plans.push_back(planFromJson(j, manifest.string()));
    const int done = j.value("units_done", -1);
    std::vector<Row> r = readRows(fs::path(d) / "units.csv");
    std::set<int> u;
    for (const Row& row : r) {
      if (!plans.back().mine(row.unit)) throw CliError(d + ": unit " + std::to_string(row.unit) + " is not of its shard");
      u.insert(row.unit);
    }
    if (static_cast<int>(u.size()) != done)
      throw CliError(d + ": units.csv holds " + std::to_string(u.size()) + " trial(s), the manifest says " +
                     std::to_string(done));
    rows.insert(rows.end(), r.begin(), r.end());
  }
  const SweepPlan& p0 = plans.front();
  std::set<int> shards_seen;
  for (size_t i = 0; i < plans.size(); ++i) {
    const SweepPlan& p = plans[i];
    if (p.fingerprint != p0.fingerprint || p.shards != p0.shards || p.param != p0.param || p.values != p0.values ||
        p.modes != p0.modes || p.trials != p0.trials) {
      throw CliError(o.shard_dirs[i] + ": belongs to another sweep than " + o.shard_dirs[0] +
                     " (scenario, overrides, param, values, modes, trials or shard count differ)");
    }
    if (!shards_seen.insert(p.shard).second)
      throw CliError(o.shard_dirs[i] + ": shard " + std::to_string(p.shard) + " is given twice");
  }
  std::vector<int> missing;
  for (int s = 1; s <= p0.shards; ++s)
    if (!shards_seen.count(s)) missing.push_back(s);
  if (!missing.empty()) {
    std::string m;
    for (int s : missing) m += (m.empty() ? "" : ", ") + std::to_string(s);
    throw CliError("shard(s) " + m + " of " + std::to_string(p0.shards) + " missing");
  }
  std::stable_sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) { return a.unit < b.unit; });
  SweepPlan merged = p0;
  merged.shard = merged.shards = 1;
  const fs::path dir(o.out_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create " + dir.string() + ": " + ec.message());
  writeRows(dir / "units.csv", rows);
  int failed = 0;
  std::set<int> units;
  for (const Row& r : rows)
    if (units.insert(r.unit).second && r.failed()) ++failed;
  std::ofstream(dir / "shard.json") << planJson(merged, static_cast<int>(units.size())).dump(2) << "\n";
  const bool plotted = writeTables(dir, merged, readRows(dir / "units.csv"));
  printTable(dir);
  std::cout << "merge: " << plans.size() << " shard(s), " << units.size() << " trial(s): "
            << (dir / "sweep.csv").string() << (plotted ? ", " + (dir / "sweep.png").string() : std::string()) << "\n";
  if (failed > 0) {
    std::cerr << "billetmark: " << failed << " trial(s) failed (status in units.csv)\n";
    return 4;
  }
  return 0;
}

}  // namespace

Command addSweepCommand(CLI::App& app) {
  auto o = std::make_shared<SweepOptions>();
  app.add_option("--scenario", o->scenario, "Scenario YAML file")->required()->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--param", o->param, "Scenario key to sweep, e.g. perturbations.push_torque_sigma_nm")->required();
  app.add_option("--values", o->values, "Its values, comma-separated scalars (a key that holds a list cannot "
                 "be swept)")->required();
  app.add_option("--modes", o->modes, "Relocalization modes, comma-separated")->capture_default_str();
  app.add_option("--trials", o->trials, "Trials per value and mode (0, the default: the scenario's)")
      ->check(numberFrom0(true));
  app.add_option("--jobs", o->jobs, "Trials run at once, each in a worker process (0: as many as the cores)")->capture_default_str();
  app.add_option("--shard", o->shard, "Run only part i of N of the trials (a batch array job); "
                 "combine the parts with `billetmark merge`")->capture_default_str();
  app.add_option("--out", o->out_dir, "Output directory")->required();
  return [o] { return sweepCommand(*o); };
}

Command addMergeCommand(CLI::App& app) {
  auto o = std::make_shared<MergeOptions>();
  app.add_option("shards", o->shard_dirs, "Output directories of the shards (sweep --shard i/N)")->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--out", o->out_dir, "Output directory of the merged sweep")->required();
  return [o] { return mergeCommand(*o); };
}

}  // namespace billetmark::app
