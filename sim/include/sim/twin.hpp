#pragma once
// The digital twin's physics: a Bullet (double precision) world of V-rollers, billets driven by
// the rollers' friction, the perturbations f(v) of Eq. 1, two measuring-wheel encoders and the
// chalk-marking manipulator, with ground truth for all of it. Bullet stays behind the PIMPL:
// this header needs Eigen only.
//
// Deterministic: the same TwinConfig, seed and sequence of calls give bit-identical results on
// one platform and build.
//
// Model in short (details at each accessor and config field):
// - Roller k: a static collision object (moved by the twin, not by Bullet) whose groove frame
//   G_k has its origin on the V's apex at the roller's contact line y_k:
//     T_world_G = Trans(lateral_k, y_k, pass_line + height_k + e_k cos(w t + phase_k))
//                 * RotY(-asymmetry_k / 2),   w = surface speed / contact radius.
//   Each wall carries along the line across the groove where a V-roller meets a flat face,
//   from the relief up to the flange; it touches the billet's lower face at the two ends of that
//   line clipped to the face's flat part (so roll is held by the walls, not by friction). The
//   roller's surface speed is imposed on each contact as Bullet's friction target (conveyor
//   style, m_contactMotion1), so the billet is driven by friction. Contacts are compliant
//   (stiffness, damping) and creep as rolling contacts do (a tangential force F slips at
//   F V / f), so a steady push is carried by the contacts' normal springs.
// - Billet: a dynamic rigid body with the rounded section's mass and inertia. Its contacts with
//   the rollers are computed on its exact surface (the section at the contact's distance behind
//   the head, with bow and twist; the ends' rounded edges ride on over end_ramp_length_m). An
//   end within PhysicsConfig::roller_lead_in_m (half the contact radius) beyond a roller's
//   contact line touches the roller's surface there, fallen away from the top by
//   lead^2 / (2 radius): an end that comes off-centre (a bowed billet's head) rides up the wall
//   instead of arriving inside it.
//   End-to-end contact between billets uses its sharp straight box (Bullet's box-box).
// - Pushes: see PerturbationConfig. Encoders: a wheel rolling on the billet at the station.
// - Manipulator: straight-line trapezoidal moves of the chalk tip in M, a pen axis, and a
//   compliant chalk whose contact is found every step by a ray along the tool axis against the
//   billets' actual surfaces; its force acts on the billet.
// Nothing stops a billet that is pushed hard enough from leaving the grooves or one that runs
// past the last roller from falling: scenarios keep perturbations and travel within the line.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sim/scene.hpp"
#include "sim/twin_config.hpp"

namespace billetmark::sim {

/// Velocity of a billet's centre of mass and its angular velocity, world frame.
struct BilletVelocity {
  Eigen::Vector3d linear_m_s = Eigen::Vector3d::Zero();
  Eigen::Vector3d angular_rad_s = Eigen::Vector3d::Zero();
};

/// A flaw's line on the billet's actual (deformed) surface, in the world, now.
struct FlawLineWorld {
  int flaw_id = 0;
  Eigen::Vector3d start_world = Eigen::Vector3d::Zero();  ///< at start_m behind the head, m
  Eigen::Vector3d end_world = Eigen::Vector3d::Zero();    ///< at start_m + length_m, m
};

/// One roller as realised from the seed (ground truth of the installation).
struct RollerTruth {
  int index = 0;
  double y_m = 0.0;                   ///< nominal contact line, m
  double height_offset_m = 0.0;       ///< misalignment along +Z, m
  double lateral_offset_m = 0.0;      ///< misalignment along +X, m
  double eccentricity_m = 0.0;        ///< out-of-round amplitude, m (>= 0)
  double eccentricity_phase_rad = 0.0;  ///< phase at t = 0, rad in [0, 2 pi)
  double groove_asymmetry_rad = 0.0;  ///< +X wall angle minus -X wall angle, rad
};

/// One cleaning-section push cell, now.
struct PushCellTruth {
  double centre_y_m = 0.0;
  double start_y_m = 0.0;
  double end_y_m = 0.0;
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();    ///< world, N
  Eigen::Vector3d torque_nm = Eigen::Vector3d::Zero();  ///< world, N m
  int billet_id = -1;  ///< the billet it pushed in the last step, or -1
};

/// What the pushes did to one billet at one instant (sampled every push_history_every_steps).
struct PushSample {
  double time_s = 0.0;
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();    ///< sum of the cells' forces, world, N
  Eigen::Vector3d torque_nm = Eigen::Vector3d::Zero();  ///< about the billet's centre of mass, N m
};

/// Ground truth of one encoder.
struct EncoderTruth {
  double billet_travel_m = 0.0;  ///< surface of billets that passed under the wheel, m (signed)
  double wheel_travel_m = 0.0;   ///< what the wheel rolled, m (billet travel less slip)
  double counts = 0.0;           ///< unwrapped, unquantized counts since the start
  double slip_now = 0.0;         ///< current slip fraction
  int billet_id = -1;            ///< billet under the wheel, or -1
};

enum class ManipulatorStatus : std::uint8_t { kIdle = 0, kMoving = 1, kFault = 2 };
const char* toString(ManipulatorStatus s);

/// The chalk against the billets, as found in the last step.
struct ChalkContact {
  bool touching = false;      ///< the chalk's tip is on a billet's surface
  bool bottomed_out = false;  ///< compression beyond the holder's travel (touching too)
  int billet_id = -1;         ///< the billet touched, or the one the axis hits, or -1
  double compression_m = 0.0;  ///< holder compression, m (> travel when bottomed out)
  double gap_m = 0.0;          ///< tip to surface along the axis when not touching, m (inf: none)
  double force_n = 0.0;        ///< chalk force on the billet along the tool axis, N
  Eigen::Vector3d point_world = Eigen::Vector3d::Zero();  ///< contact (or axis hit) point, m
  Eigen::Vector3d point_billet = Eigen::Vector3d::Zero();  ///< same in that billet's B, m
};

/// The manipulator now (ground truth and what the controller would read back).
struct ManipulatorState {
  ManipulatorStatus status = ManipulatorStatus::kIdle;
  std::string fault;                     ///< why it is in fault, else empty
  Eigen::Vector3d commanded_target_m = Eigen::Vector3d::Zero();  ///< last accepted target, M
  Eigen::Vector3d actual_target_m = Eigen::Vector3d::Zero();  ///< with the repeatability error, M
  Eigen::Vector3d tool_tip_m = Eigen::Vector3d::Zero();  ///< free chalk tip now (pen included), M
  Eigen::Vector3d tool_tip_world = Eigen::Vector3d::Zero();  ///< same in W
  Eigen::Vector3d velocity_m_s = Eigen::Vector3d::Zero();    ///< arm velocity, M
  double pen_extension = 0.0;  ///< 0 = up (retracted by pen_lift_m), 1 = down
  bool pen_down_commanded = false;
  int moves_accepted = 0;
  ChalkContact chalk;
};

/// One pen-down episode on one billet: the chalk's trace in B with the counters of how it went.
struct ChalkStrokeRecord {
  ChalkStroke stroke;         ///< flaw id, chalk width, contact points on the billet (B)
  int billet_id = -1;         ///< the billet the points lie on (-1: never touched one)
  double start_time_s = 0.0;  ///< pen down (or the switch to this billet), s
  double end_time_s = 0.0;    ///< the chalk leaving the surface after pen up, or the last step so far, s
  int touching_steps = 0;     ///< steps with the chalk on the surface
  int missed_steps = 0;       ///< steps with the pen fully down and no surface within reach
  int bottomed_out_steps = 0;  ///< steps with compression beyond the holder's travel
  double max_compression_m = 0.0;
  bool open = true;  ///< the pen is still down on it, or its chalk still on the surface after pen up
};

/// Result of Twin::run().
struct TwinRunResult {
  bool completed = false;  ///< every billet travelled config.travel_m
  std::int64_t steps = 0;
  double time_s = 0.0;
  std::string message;  ///< why not completed
};

/// Why the manipulator refused a move (Twin::moveTo).
enum class MoveRefusal {
  kNone,              ///< accepted
  kBusy,              ///< a move is still in progress (braking from the last one, say)
  kFault,             ///< the manipulator is in fault
  kBadRequest,        ///< non-finite target or a speed <= 0
  kOutsideWorkspace,  ///< the target lies outside the workspace (this puts it in fault)
};

class Twin {
 public:
  /// Validates `config` (throws std::invalid_argument with validate()'s text) and builds the
  /// line with perturbations drawn from `seed`.
  Twin(const TwinConfig& config, std::uint64_t seed);
  ~Twin();
  Twin(Twin&&) noexcept;
  Twin& operator=(Twin&&) noexcept;
  Twin(const Twin&) = delete;
  Twin& operator=(const Twin&) = delete;

  const TwinConfig& config() const;
  std::uint64_t seed() const;

  // ---- billets -------------------------------------------------------------------------------
  /// Places a billet ridge-up in the grooves with its head at Y = head_y_m (seated, see
  /// PhysicsConfig::initial_clearance_m and billet_starts_at_line_speed). Returns its id (0, 1,
  /// ...). Throws std::invalid_argument when validateBillet or validateFlaws refuse it.
  int addBillet(const BilletGeometry& geometry, std::vector<FlawLine> flaws, double head_y_m);
  int billetCount() const;
  const BilletGeometry& billetGeometry(int id) const;
  const std::vector<FlawLine>& billetFlaws(int id) const;
  double billetMassKg(int id) const;
  /// T_world_billet: the B frame (scene.hpp: origin at the head on the ridge).
  Eigen::Isometry3d billetPose(int id) const;
  BilletVelocity billetVelocity(int id) const;
  /// Distance the billet's head moved along +Y since addBillet, m.
  double billetTravel(int id) const;
  /// Takes a billet out of the physics for good: from the next step it moves along +Y at the
  /// rollers' surface speed as it lies, touching nothing (no rollers, pushes, encoders, chalk or
  /// fault check). For a billet gone downstream of every station, which nothing measures any
  /// more but the scene and the audit still name: its cost per step is then nil. Throws
  /// std::logic_error while the chalk draws on it.
  void retireBillet(int id);
  bool billetRetired(int id) const;
  /// Each flaw's line on the actual surface, in the world, now.
  std::vector<FlawLineWorld> flawLinesWorld(int id) const;
  /// A point given in B (e.g. deformBilletPoint of a face point) in the world, now.
  Eigen::Vector3d billetPointWorld(int id, const Eigen::Vector3d& p_b) const;

  // ---- time ------------------------------------------------------------------------------------
  /// Advances one physics step of config.physics.time_step_s.
  void step();
  /// "" while every billet over the roller table rests in its grooves; otherwise why not, from
  /// the first step one was seen off it (fallen through, thrown off, not finite). It stays set.
  const std::string& physicsFault() const;
  /// Changes the rollers' surface speed from now on (the line stopping or starting; the
  /// eccentricities keep their phase). Throws std::invalid_argument for a negative or
  /// non-finite speed.
  void setRollerSurfaceSpeed(double speed_m_s);
  double rollerSurfaceSpeed() const;
  /// Steps until timeS() has advanced by at least `seconds`.
  void stepFor(double seconds);
  /// Steps until every billet travelled config.travel_m (or max_run_time_s passed).
  TwinRunResult run();
  double timeS() const;
  std::int64_t stepCount() const;

  // ---- encoders --------------------------------------------------------------------------------
  int numEncoders() const;  ///< number of encoders configured (config.encoders)
  /// Raw 32-bit count of encoder k (wraps modulo 2^32, decreases when the billet runs back).
  std::uint32_t encoderCount(int k) const;
  EncoderTruth encoderTruth(int k) const;

  // ---- manipulator (frame M) -------------------------------------------------------------------
  /// Starts a straight move of the chalk tip (as it is with the pen down) to `tool_tip_in_m` at
  /// up to `speed_m_s` (clamped to max_speed_m_s) with max_acceleration_m_s2, trapezoidal. The
  /// target reached is off by the repeatability error drawn for this move. Returns "" when
  /// accepted; otherwise why not (busy moving, in fault, bad speed); a target outside the
  /// workspace is refused and puts the manipulator in fault. `refusal`, when given, receives
  /// the reason as a type (kNone when accepted), for callers that act on it.
  std::string moveTo(const Eigen::Vector3d& tool_tip_in_m, double speed_m_s, MoveRefusal* refusal = nullptr);
  /// Lowers the pen (over pen_time_s) and starts a stroke for `flaw_id` (-1: none).
  void penDown(int flaw_id = -1);
  /// Lifts the pen (over pen_time_s); the stroke closes at the first step the chalk is off the
  /// surface, as the retracting tip takes up the holder's compression first.
  void penUp();
  /// Stops a move with the acceleration limit; the target is then where it stopped.
  void stopMotion();
  /// Leaves fault for idle (the cause is kept in the state until the next fault).
  void clearFault();
  ManipulatorStatus manipulatorStatus() const;
  ManipulatorState manipulatorState() const;
  /// Every stroke so far, in the order they began (open ones included).
  const std::vector<ChalkStrokeRecord>& chalkStrokes() const;

  // ---- ground truth of the perturbations ----------------------------------------------------
  const std::vector<RollerTruth>& rollers() const;
  /// Groove frame G of roller k now (see the top of this file).
  Eigen::Isometry3d rollerGroovePose(int k) const;
  std::vector<PushCellTruth> pushCells() const;
  const std::vector<PushSample>& pushHistory(int billet_id) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace billetmark::sim
