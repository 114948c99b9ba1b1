#include "sim/twin_config.hpp"

#include <cmath>
#include <sstream>
#include <utility>

namespace billetmark::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
const double kSqrt2 = std::sqrt(2.0);

/// Collects "field: problem" items, "; "-separated, each field with the caller's prefix.
class Problems {
 public:
  explicit Problems(std::string prefix = "") : prefix_(std::move(prefix)) {}
  void add(const std::string& field, const std::string& what) {
    if (!text_.empty()) text_ += "; ";
    text_ += prefix_ + field + " " + what;
  }
  /// Adds every "; "-separated item of a nested validate(), its field prefixed by `member`.
  void merge(const std::string& member, const std::string& problems) {
    std::size_t pos = 0;
    while (!problems.empty() && pos <= problems.size()) {
      const std::size_t next = problems.find("; ", pos);
      if (!text_.empty()) text_ += "; ";
      text_ += prefix_ + member + problems.substr(pos, next == std::string::npos ? next : next - pos);
      if (next == std::string::npos) break;
      pos = next + 2;
    }
  }
  const std::string& text() const { return text_; }

 private:
  std::string prefix_;
  std::string text_;
};

std::string num(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

bool finite(double x) { return std::isfinite(x); }
bool finite(const Eigen::Vector3d& v) { return v.allFinite(); }

void positive(Problems& p, const char* field, double x, const char* unit) {
  if (!finite(x) || x <= 0.0) p.add(field, "must be > 0 " + std::string(unit) + ", got " + num(x));
}
void nonNegative(Problems& p, const char* field, double x, const char* unit) {
  if (!finite(x) || x < 0.0) p.add(field, "must be >= 0 " + std::string(unit) + ", got " + num(x));
}
void isFinite(Problems& p, const char* field, double x) {
  if (!finite(x)) p.add(field, "must be finite, got " + num(x));
}

}  // namespace

// ---- LineConfig ------------------------------------------------------------------------------

std::vector<double> LineConfig::rollerYs() const {
  std::vector<double> ys;
  if (!(roller_pitch_m > 0.0) || !finite(first_roller_y_m) || !finite(last_roller_y_m)) return ys;
  const double n = std::floor((last_roller_y_m - first_roller_y_m) / roller_pitch_m + 1e-9);
  for (int k = 0; k <= static_cast<int>(n); ++k) ys.push_back(first_roller_y_m + k * roller_pitch_m);
  return ys;
}

std::string LineConfig::validate() const {
  Problems p;
  positive(p, "roller_pitch_m", roller_pitch_m, "m");
  isFinite(p, "first_roller_y_m", first_roller_y_m);
  isFinite(p, "last_roller_y_m", last_roller_y_m);
  isFinite(p, "pass_line_z_m", pass_line_z_m);
  if (finite(first_roller_y_m) && finite(last_roller_y_m) && last_roller_y_m <= first_roller_y_m)
    p.add("last_roller_y_m", "must be > first_roller_y_m (" + num(first_roller_y_m) + "), got " +
                                 num(last_roller_y_m));
  if (roller_pitch_m > 0.0 && finite(first_roller_y_m) && finite(last_roller_y_m) &&
      (last_roller_y_m - first_roller_y_m) / roller_pitch_m > 10000.0)
    p.add("roller_pitch_m", "gives more than 10000 rollers between first_roller_y_m and last_roller_y_m");
  positive(p, "groove_depth_m", groove_depth_m, "m");
  nonNegative(p, "groove_bottom_relief_m", groove_bottom_relief_m, "m");
  if (groove_depth_m > 0.0 && groove_bottom_relief_m >= groove_depth_m * kSqrt2)
    p.add("groove_bottom_relief_m", "must be shorter than the wall (groove_depth_m * sqrt 2 = " +
                                        num(groove_depth_m * kSqrt2) + " m), got " +
                                        num(groove_bottom_relief_m));
  positive(p, "roller_contact_radius_m", roller_contact_radius_m, "m");
  nonNegative(p, "roller_surface_speed_m_s", roller_surface_speed_m_s, "m/s");
  isFinite(p, "detection_y_m", detection_y_m);
  isFinite(p, "cleaning_start_y_m", cleaning_start_y_m);
  isFinite(p, "cleaning_end_y_m", cleaning_end_y_m);
  isFinite(p, "camera3d_y_m", camera3d_y_m);
  isFinite(p, "chalk_y_m", chalk_y_m);
  if (cleaning_end_y_m <= cleaning_start_y_m)
    p.add("cleaning_end_y_m", "must be > cleaning_start_y_m (" + num(cleaning_start_y_m) + "), got " +
                                  num(cleaning_end_y_m));
  if (camera3d_y_m <= detection_y_m)
    p.add("camera3d_y_m", "must be downstream of detection_y_m (" + num(detection_y_m) + "), got " +
                              num(camera3d_y_m));
  if (chalk_y_m <= camera3d_y_m)
    p.add("chalk_y_m", "must be downstream of camera3d_y_m (" + num(camera3d_y_m) + "), got " +
                           num(chalk_y_m));
  if (first_roller_y_m >= detection_y_m)
    p.add("first_roller_y_m", "must be before detection_y_m (" + num(detection_y_m) +
                                  "): the rollers carry the billet into detection, got " +
                                  num(first_roller_y_m));
  if (last_roller_y_m <= chalk_y_m)
    p.add("last_roller_y_m", "must be beyond chalk_y_m (" + num(chalk_y_m) + "), got " +
                                 num(last_roller_y_m));
  return p.text();
}

// ---- PhysicsConfig ---------------------------------------------------------------------------

std::string PhysicsConfig::validate() const {
  Problems p;
  if (!finite(time_step_s) || time_step_s <= 0.0 || time_step_s > 0.01)
    p.add("time_step_s", "must be in (0, 0.01] s, got " + num(time_step_s));
  if (solver_iterations < 1 || solver_iterations > 1000)
    p.add("solver_iterations", "must be in [1, 1000], got " + std::to_string(solver_iterations));
  nonNegative(p, "solver_residual_threshold", solver_residual_threshold, "(N s)^2");
  nonNegative(p, "gravity_m_s2", gravity_m_s2, "m/s^2");
  nonNegative(p, "friction", friction, "");
  nonNegative(p, "rolling_friction", rolling_friction, "m");
  if (!finite(restitution) || restitution < 0.0 || restitution > 1.0)
    p.add("restitution", "must be in [0, 1], got " + num(restitution));
  nonNegative(p, "billet_billet_friction", billet_billet_friction, "");
  nonNegative(p, "contact_stiffness_n_m", contact_stiffness_n_m, "N/m");
  nonNegative(p, "contact_damping_n_s_m", contact_damping_n_s_m, "N s/m");
  if (contact_stiffness_n_m > 0.0 && contact_damping_n_s_m == 0.0 && finite(time_step_s) &&
      time_step_s > 0.0 && contact_stiffness_n_m * time_step_s < 1e-12)
    p.add("contact_stiffness_n_m", "too small to hold anything at this time step");
  nonNegative(p, "creep_coefficient_n", creep_coefficient_n, "N");
  positive(p, "contact_threshold_m", contact_threshold_m, "m");
  if (finite(contact_threshold_m) && contact_threshold_m > 0.02)
    p.add("contact_threshold_m", "must be <= 0.02 m, got " + num(contact_threshold_m));
  nonNegative(p, "end_ramp_length_m", end_ramp_length_m, "m");
  nonNegative(p, "end_ramp_depth_m", end_ramp_depth_m, "m");
  nonNegative(p, "roller_lead_in_m", roller_lead_in_m, "m");
  // A roller within the lead-in of a billet end must be one the twin keeps moving.
  if (finite(roller_lead_in_m) && finite(roller_wake_margin_m) && roller_wake_margin_m >= 0.0 &&
      roller_lead_in_m > roller_wake_margin_m)
    p.add("roller_lead_in_m", "must be <= roller_wake_margin_m (" + num(roller_wake_margin_m) + " m), got " +
                                  num(roller_lead_in_m));
  nonNegative(p, "initial_clearance_m", initial_clearance_m, "m");
  if (finite(initial_clearance_m) && initial_clearance_m > 0.01)
    p.add("initial_clearance_m", "must be <= 0.01 m (a drop, not a fall), got " +
                                     num(initial_clearance_m));
  nonNegative(p, "roller_wake_margin_m", roller_wake_margin_m, "m");
  return p.text();
}

// ---- PerturbationConfig ----------------------------------------------------------------------

bool PerturbationConfig::pushesOn() const {
  return (push_force_sigma_n.array() != 0.0).any() || (push_torque_sigma_nm.array() != 0.0).any();
}

std::string PerturbationConfig::validate() const {
  Problems p;
  nonNegative(p, "roller_height_sigma_m", roller_height_sigma_m, "m");
  nonNegative(p, "roller_lateral_sigma_m", roller_lateral_sigma_m, "m");
  nonNegative(p, "roller_eccentricity_sigma_m", roller_eccentricity_sigma_m, "m");
  nonNegative(p, "groove_asymmetry_sigma_rad", groove_asymmetry_sigma_rad, "rad");
  if (finite(roller_height_sigma_m) && roller_height_sigma_m > 0.01)
    p.add("roller_height_sigma_m", "must be <= 0.01 m (a misalignment, not a step), got " +
                                       num(roller_height_sigma_m));
  if (finite(roller_lateral_sigma_m) && roller_lateral_sigma_m > 0.01)
    p.add("roller_lateral_sigma_m", "must be <= 0.01 m, got " + num(roller_lateral_sigma_m));
  if (finite(roller_eccentricity_sigma_m) && roller_eccentricity_sigma_m > 0.005)
    p.add("roller_eccentricity_sigma_m", "must be <= 0.005 m, got " + num(roller_eccentricity_sigma_m));
  if (finite(groove_asymmetry_sigma_rad) && groove_asymmetry_sigma_rad > 5.0 * kPi / 180.0)
    p.add("groove_asymmetry_sigma_rad", "must be <= 5 degrees, got " + num(groove_asymmetry_sigma_rad));
  if (!finite(push_force_sigma_n) || (push_force_sigma_n.array() < 0.0).any())
    p.add("push_force_sigma_n", "components must be >= 0 N");
  if (!finite(push_torque_sigma_nm) || (push_torque_sigma_nm.array() < 0.0).any())
    p.add("push_torque_sigma_nm", "components must be >= 0 N m");
  positive(p, "push_correlation_length_m", push_correlation_length_m, "m");
  positive(p, "push_correlation_time_s", push_correlation_time_s, "s");
  if (push_history_every_steps < 0)
    p.add("push_history_every_steps", "must be >= 0, got " + std::to_string(push_history_every_steps));
  return p.text();
}

// ---- EncoderConfig ---------------------------------------------------------------------------

double EncoderConfig::countsPerMetre() const {
  return pulses_per_revolution * counts_per_pulse / (kPi * wheel_diameter_m);
}

std::string EncoderConfig::validate() const {
  Problems p;
  if (name.empty()) p.add("name", "must not be empty");
  isFinite(p, "y_m", y_m);
  if (pulses_per_revolution < 1)
    p.add("pulses_per_revolution", "must be >= 1, got " + std::to_string(pulses_per_revolution));
  if (counts_per_pulse != 1 && counts_per_pulse != 2 && counts_per_pulse != 4)
    p.add("counts_per_pulse", "must be 1, 2 or 4, got " + std::to_string(counts_per_pulse));
  positive(p, "wheel_diameter_m", wheel_diameter_m, "m");
  if (!finite(slip_fraction) || slip_fraction < 0.0 || slip_fraction >= 1.0)
    p.add("slip_fraction", "must be in [0, 1), got " + num(slip_fraction));
  nonNegative(p, "slip_sigma", slip_sigma, "");
  if (finite(slip_sigma) && slip_sigma > 0.1) p.add("slip_sigma", "must be <= 0.1, got " + num(slip_sigma));
  positive(p, "slip_correlation_length_m", slip_correlation_length_m, "m");
  return p.text();
}

std::vector<EncoderConfig> defaultEncoders() {
  EncoderConfig e1;
  e1.name = "E1";
  e1.y_m = 0.0;
  EncoderConfig e2;
  e2.name = "E2";
  e2.y_m = 10.0;
  return {e1, e2};
}

// ---- ManipulatorConfig -----------------------------------------------------------------------

Eigen::Isometry3d ManipulatorConfig::defaultPose() {
  // Installed by hand: half a degree of yaw and a third of a degree of tilt, 50 mm off centre.
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(0.5 * kPi / 180.0, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(0.3 * kPi / 180.0, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.05, 11.8, 0.95);
  return T;
}

std::string ManipulatorConfig::validate() const {
  Problems p;
  const Eigen::Matrix3d R = T_world_M.linear();
  if (!T_world_M.matrix().allFinite() ||
      (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-9 ||
      R.determinant() < 0.0)
    p.add("T_world_M", "must be a rigid transform (orthonormal rotation, det +1)");
  if (!finite(tool_axis_in_m) || std::abs(tool_axis_in_m.norm() - 1.0) > 1e-9)
    p.add("tool_axis_in_m", "must be a unit vector");
  positive(p, "max_speed_m_s", max_speed_m_s, "m/s");
  positive(p, "max_acceleration_m_s2", max_acceleration_m_s2, "m/s^2");
  nonNegative(p, "repeatability_sigma_m", repeatability_sigma_m, "m");
  if (!finite(workspace_min_m) || !finite(workspace_max_m) ||
      (workspace_max_m.array() <= workspace_min_m.array()).any())
    p.add("workspace_max_m", "must exceed workspace_min_m on every axis");
  else if (!finite(home_m) || (home_m.array() < workspace_min_m.array()).any() ||
           (home_m.array() > workspace_max_m.array()).any())
    p.add("home_m", "must lie inside the workspace");
  nonNegative(p, "pen_lift_m", pen_lift_m, "m");
  positive(p, "pen_time_s", pen_time_s, "s");
  positive(p, "chalk_travel_m", chalk_travel_m, "m");
  nonNegative(p, "chalk_preload_n", chalk_preload_n, "N");
  nonNegative(p, "chalk_stiffness_n_m", chalk_stiffness_n_m, "N/m");
  positive(p, "chalk_width_m", chalk_width_m, "m");
  nonNegative(p, "chalk_point_spacing_m", chalk_point_spacing_m, "m");
  return p.text();
}

// ---- TwinConfig ------------------------------------------------------------------------------

std::string TwinConfig::validate() const {
  Problems p;
  p.merge("line.", line.validate());
  p.merge("physics.", physics.validate());
  p.merge("perturbations.", perturbations.validate());
  for (std::size_t k = 0; k < encoders.size(); ++k)
    p.merge("encoders[" + std::to_string(k) + "].", encoders[k].validate());
  p.merge("manipulator.", manipulator.validate());
  // The fall lead^2 / (2 R) is the circle's to 7% at half the radius, and beyond it falls short.
  if (finite(physics.roller_lead_in_m) && line.roller_contact_radius_m > 0.0 &&
      physics.roller_lead_in_m > 0.5 * line.roller_contact_radius_m)
    p.add("physics.roller_lead_in_m", "must be <= half line.roller_contact_radius_m (" +
                                          num(0.5 * line.roller_contact_radius_m) + " m), got " +
                                          num(physics.roller_lead_in_m));
  nonNegative(p, "travel_m", travel_m, "m");
  positive(p, "max_run_time_s", max_run_time_s, "s");
  if (travel_m > 0.0 && line.roller_surface_speed_m_s == 0.0)
    p.add("travel_m", "asks for " + num(travel_m) +
                          " m of travel but line.roller_surface_speed_m_s is 0: the billet cannot get there");
  if (travel_m > 0.0 && line.roller_surface_speed_m_s > 0.0 && finite(max_run_time_s) &&
      travel_m / line.roller_surface_speed_m_s > max_run_time_s)
    p.add("max_run_time_s", "(" + num(max_run_time_s) + " s) is shorter than travel_m at the line speed (" +
                                num(travel_m / line.roller_surface_speed_m_s) + " s)");
  return p.text();
}

// ---- billets and flaws -----------------------------------------------------------------------

std::string validateBillet(const BilletGeometry& g, const LineConfig& line) {
  Problems p("billet.");
  positive(p, "width_m", g.width_m, "m");
  positive(p, "length_m", g.length_m, "m");
  nonNegative(p, "corner_radius_m", g.corner_radius_m, "m");
  positive(p, "density_kg_m3", g.density_kg_m3, "kg/m^3");
  isFinite(p, "bow_m", g.bow_m);
  isFinite(p, "twist_rad_per_m", g.twist_rad_per_m);
  if (!p.text().empty()) return p.text();
  if (g.corner_radius_m >= 0.5 * g.width_m)
    p.add("corner_radius_m", "must be < width_m / 2 (" + num(0.5 * g.width_m) + " m), got " +
                                 num(g.corner_radius_m));
  const double half_diagonal = g.width_m / kSqrt2;
  if (half_diagonal > line.groove_depth_m)
    p.add("width_m", num(g.width_m) + " m is wider than the groove carries: its side corners (" +
                         num(half_diagonal) + " m above the apex) stand above the flange (line.groove_depth_m " +
                         num(line.groove_depth_m) + " m)");
  if (g.width_m - g.corner_radius_m <= line.groove_bottom_relief_m)
    p.add("width_m", num(g.width_m) + " m is too narrow: its flat faces end within the groove's relief (line.groove_bottom_relief_m " +
                         num(line.groove_bottom_relief_m) + " m)");
  if (g.length_m < line.roller_pitch_m)
    p.add("length_m", num(g.length_m) + " m is shorter than line.roller_pitch_m (" +
                          num(line.roller_pitch_m) + " m): it would fall between rollers");
  if (std::abs(g.bow_m) > 0.05)
    p.add("bow_m", "must be within +-0.05 m (the contact model bends sections, not the axis), got " +
                       num(g.bow_m));
  if (std::abs(g.twist_rad_per_m * g.length_m) > 0.2)
    p.add("twist_rad_per_m", "twists the billet by more than 0.2 rad end to end (" +
                                 num(g.twist_rad_per_m * g.length_m) + " rad)");
  return p.text();
}

std::string validateFlaws(const std::vector<FlawLine>& flaws, const BilletGeometry& g) {
  Problems p;
  for (std::size_t i = 0; i < flaws.size(); ++i) {
    const FlawLine& f = flaws[i];
    const std::string at = "flaws[" + std::to_string(i) + "].";
    if (f.face != BilletFace::kA && f.face != BilletFace::kB) p.add(at + "face", "must be A or B");
    if (!finite(f.across_m) || f.across_m < 0.0 || f.across_m > g.width_m)
      p.add(at + "across_m", "must be in [0, billet width " + num(g.width_m) + "] m, got " + num(f.across_m));
    if (!finite(f.start_m) || f.start_m < 0.0)
      p.add(at + "start_m", "must be >= 0 m, got " + num(f.start_m));
    if (!finite(f.length_m) || f.length_m <= 0.0)
      p.add(at + "length_m", "must be > 0 m, got " + num(f.length_m));
    else if (finite(f.start_m) && f.start_m + f.length_m > g.length_m)
      p.add(at + "length_m", "runs past the tail (start_m + length_m = " + num(f.start_m + f.length_m) +
                                 " m > billet length " + num(g.length_m) + " m)");
    if (!finite(f.width_m) || f.width_m <= 0.0)
      p.add(at + "width_m", "must be > 0 m, got " + num(f.width_m));
    for (std::size_t j = 0; j < i; ++j)
      if (flaws[j].id == f.id) p.add(at + "id", std::to_string(f.id) + " repeats flaws[" + std::to_string(j) + "].id");
  }
  return p.text();
}

}  // namespace billetmark::sim
