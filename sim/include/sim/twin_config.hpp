#pragma once
// Configuration of the twin's physics: the roller table, Bullet's settings, the perturbations
// f(v) drawn from the seed, the encoders and the manipulator with its chalk. Plain structs with
// defaults (the default line of shared/DESIGN.md) and validate() that names the bad field.
//
// Eigen only; SI inside (m, s, rad, N, kg). Frames as in scene.hpp: world W (+Y along travel, +Z
// up, origin on the detection station's plane Y = 0 on the table's centre line), billet B,
// groove G of a roller (origin on the V's apex at the roller's contact line), manipulator M.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "sim/scene.hpp"

namespace billetmark::sim {

/// The roller table: V-rollers with a 90 degree groove (the angle of the square billet's lower
/// corner; fixed) at a constant pitch, and the stations along it.
struct LineConfig {
  double first_roller_y_m = -15.0;  ///< contact line of the first roller, m (before detection)
  double last_roller_y_m = 27.0;    ///< no roller beyond this, m (a 14 m tail past the chalk)
  double roller_pitch_m = 2.0;      ///< distance between neighbouring rollers, m
  double pass_line_z_m = 0.0;       ///< Z of the nominal grooves' apex (the V's bottom line), m
  double groove_depth_m = 0.120;    ///< apex to flange top, vertical, m (side corners of a 140 mm
                                    ///< billet are 99 mm above the apex: 21 mm of flange left)
  double groove_bottom_relief_m = 0.015;  ///< along each wall from the apex the groove is relieved
                                          ///< and carries nothing (keeps the corner free), m
  double roller_contact_radius_m = 0.15;  ///< roller radius at the contact line, m: sets the
                                          ///< angular speed and so the eccentricity's period
  double roller_surface_speed_m_s = 0.2;  ///< surface speed of every roller along +Y, m/s
  double detection_y_m = 0.0;             ///< 2D detection station and encoder E1, m
  double cleaning_start_y_m = 1.0;        ///< magnetic-particle cleaning section from, m
  double cleaning_end_y_m = 9.0;          ///< ... to, m
  double camera3d_y_m = 10.0;             ///< 3D camera and encoder E2, m
  double chalk_y_m = 11.8;                ///< chalk station (manipulator), m

  /// Y of every roller's contact line, first to last.
  std::vector<double> rollerYs() const;
  /// Empty when valid; otherwise every problem, each naming its field, "; "-separated.
  std::string validate() const;
};

/// Bullet's integration and contact model.
struct PhysicsConfig {
  double time_step_s = 0.001;       ///< one Twin::step(), s
  int solver_iterations = 10;       ///< sequential-impulse iterations per step (at most)
  double solver_residual_threshold = 1.0e-6;  ///< stop iterating once the sum of squared impulse
                                           ///< corrections is below this, (N s)^2; 0: all iterations.
                                           ///< 1e-6: about 5e-5 of a 14 m billet's weight impulse
  double gravity_m_s2 = 9.81;       ///< along -Z, m/s^2
  double friction = 0.4;            ///< billet-roller Coulomb coefficient (scaled steel on steel)
  double rolling_friction = 0.0;    ///< billet-roller rolling friction, m (0: off; the billet slides
                                    ///< in the V, it does not roll; > 0 adds 3 solver rows a contact)
  double restitution = 0.0;         ///< billet-roller restitution, 0..1
  double billet_billet_friction = 0.3;  ///< between billets touching end to end
  double contact_stiffness_n_m = 2.0e8;  ///< per contact point (two per groove wall): Hertzian line
                                         ///< contact in series with bearings and frame, N/m; 0 = rigid
  double contact_damping_n_s_m = 1.0e5;  ///< per contact point, N s/m (about half critical for a
                                         ///< 14 m billet on 7 rollers)
  double creep_coefficient_n = 4.0e6;  ///< rolling-contact creep (Kalker's linear theory) of one
                                       ///< contact point: a tangential force F makes it slip at
                                       ///< F V / f, V the surface speed, N (steel line contact of
                                       ///< ~0.1 m under ~1 kN); 0: Coulomb stick until mu N
  double contact_threshold_m = 0.002;  ///< gap below which a wall point becomes a contact, m
  double end_ramp_length_m = 0.05;  ///< within this of the head or tail the billet's contact surface
                                    ///< recedes linearly ...
  double end_ramp_depth_m = 0.003;  ///< ... to this at the end face, m: the cut end's rounded edge
                                    ///< riding onto a roller instead of hitting it
  double roller_lead_in_m = 0.075;  ///< a roller whose contact line lies within this beyond a
                                    ///< billet end touches that end's section, where the roller's
                                    ///< surface has fallen away by lead^2 / (2 contact radius): the
                                    ///< end rides up onto the roller, m (at most half the
                                    ///< contact radius and the roller wake margin; 0: contacts on
                                    ///< the contact line only)
  double initial_clearance_m = 0.0002;  ///< addBillet places the billet this far above its seat, m
  bool billet_starts_at_line_speed = true;  ///< addBillet gives it the roller surface speed;
                                            ///< false: at rest, friction accelerates it
  double roller_wake_margin_m = 1.0;  ///< rollers farther than this from every billet are not
                                      ///< moved (eccentricity) nor their AABB refreshed, m

  std::string validate() const;
};

/// The perturbations f(v) of Eq. 1, each drawn from the twin's seed. All zero: perturbations off.
struct PerturbationConfig {
  double roller_height_sigma_m = 0.0;      ///< per-roller height misalignment (Gaussian), m
  double roller_lateral_sigma_m = 0.0;     ///< per-roller lateral (X) misalignment (Gaussian), m
  double roller_eccentricity_sigma_m = 0.0;  ///< out-of-round amplitude, half-normal with this RMS, m;
                                             ///< phase uniform; the groove bobs by a cos(w t + phase)
  double groove_asymmetry_sigma_rad = 0.0;  ///< wall-angle difference (+X wall minus -X wall), Gaussian,
                                            ///< rad; the 90 degree V turns about its apex by half of it
  /// Cleaning-section pushes from brushes and jets: the section is cut into cells of one
  /// correlation length; each cell pushes the billet part above it at the billet's centre axis
  /// with a force and a torque (world axes), each component an Ornstein-Uhlenbeck process of the
  /// given standard deviation and correlation time, independent between cells.
  Eigen::Vector3d push_force_sigma_n = Eigen::Vector3d::Zero();    ///< (X, Y, Z), N
  Eigen::Vector3d push_torque_sigma_nm = Eigen::Vector3d::Zero();  ///< about (X, Y, Z), N m
  double push_correlation_length_m = 1.0;  ///< cell length along the section, m
  double push_correlation_time_s = 0.5;    ///< OU correlation time of each component, s
  int push_history_every_steps = 0;        ///< record the pushes on each billet every n steps; 0 = off
                                           ///< (the default: it grows with billets x run time)
  /// The roller table's installation tolerances (height and lateral misalignment, out-of-round
  /// amplitude, groove asymmetry) drawn from this seed: every twin that carries the same one
  /// runs on the same roller table (one site). Unset: drawn from the twin's own seed, a new
  /// roller table for every twin. The eccentricity's phase always comes from the twin's seed
  /// (where each roller stands in its turn when a billet arrives).
  std::optional<std::uint64_t> installation_seed;

  /// Whether any cleaning push is switched on.
  bool pushesOn() const;
  std::string validate() const;
};

/// A measuring wheel riding on the billet at one station, with a quadrature counter.
struct EncoderConfig {
  std::string name = "E1";
  double y_m = 0.0;                 ///< station along the line, m
  int pulses_per_revolution = 2500;  ///< of the encoder on the wheel
  int counts_per_pulse = 4;          ///< 1, 2 or 4 (quadrature decoding): quantization of the count
  double wheel_diameter_m = 0.2;     ///< measuring wheel, m
  double slip_fraction = 0.0;        ///< mean share of the billet's travel the wheel does not roll, 0..1
  double slip_sigma = 0.0;           ///< standard deviation of the slip fraction about the mean
  double slip_correlation_length_m = 0.5;  ///< slip varies as an OU process in travel, m
  std::uint32_t initial_count = 0;   ///< raw count before any travel (32-bit, wraps)

  /// Counts per metre of billet travel without slip.
  double countsPerMetre() const;
  std::string validate() const;
};

/// The default two encoders: E1 at the detection station, E2 at the 3D camera.
std::vector<EncoderConfig> defaultEncoders();

/// The marking manipulator with its compliant chalk holder.
struct ManipulatorConfig {
  /// True pose of the robot base frame M in the world (what calibration must find): Y_m along
  /// travel, at the chalk station, 0.95 m above the pass line, with a small installation error.
  Eigen::Isometry3d T_world_M = defaultPose();
  Eigen::Vector3d tool_axis_in_m = -Eigen::Vector3d::UnitZ();  ///< pressing direction in M, unit
  double max_speed_m_s = 0.5;         ///< tool speed limit, m/s
  double max_acceleration_m_s2 = 2.0;  ///< tool acceleration limit, m/s^2
  double repeatability_sigma_m = 1.0e-4;  ///< each move's target error, per axis (Gaussian), m
  Eigen::Vector3d workspace_min_m{-0.40, -0.40, -0.95};  ///< reachable box in M, m
  Eigen::Vector3d workspace_max_m{0.40, 0.40, -0.20};    ///< ...
  Eigen::Vector3d home_m{0.0, 0.0, -0.30};  ///< chalk tip (pen down) at the start, M, m
  double pen_lift_m = 0.030;  ///< pen up retracts the chalk tip this far against the tool axis, m
  double pen_time_s = 0.15;   ///< full pen down or up stroke, s
  double chalk_travel_m = 0.015;      ///< compliant travel of the holder along the tool axis, m
  double chalk_preload_n = 5.0;       ///< spring preload of the holder, N
  double chalk_stiffness_n_m = 400.0;  ///< holder spring rate, N/m
  double chalk_width_m = 0.008;        ///< width of the line the chalk leaves, m
  double chalk_point_spacing_m = 0.0005;  ///< stroke points closer than this are not stored, m
  bool chalk_pushes_billet = true;        ///< apply the chalk's contact force to the billet

  static Eigen::Isometry3d defaultPose();
  std::string validate() const;
};

/// Everything the twin's physics needs, and the run it is asked for.
struct TwinConfig {
  LineConfig line;
  PhysicsConfig physics;
  PerturbationConfig perturbations;
  std::vector<EncoderConfig> encoders = defaultEncoders();
  ManipulatorConfig manipulator;
  double travel_m = 0.0;        ///< Twin::run() steps until every billet travelled this far, m;
                                ///< 0: the caller steps
  double max_run_time_s = 600.0;  ///< Twin::run() gives up after this much simulated time, s

  std::string validate() const;
};

/// Whether the line can carry `billet`: empty, or what is wrong naming the field ("billet.width_m
/// ..."). Refuses a billet whose side corners would stand above the flange (wider than the
/// groove carries), one whose faces do not reach past the groove's relief, and deformations
/// beyond what the contact model represents.
std::string validateBillet(const BilletGeometry& billet, const LineConfig& line);

/// Empty, or what is wrong with flaws[i] on `billet`, naming the field ("flaws[1].across_m ...").
std::string validateFlaws(const std::vector<FlawLine>& flaws, const BilletGeometry& billet);

}  // namespace billetmark::sim
