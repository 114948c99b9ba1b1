#include "sim/twin.hpp"

#include <btBulletDynamicsCommon.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "groove_contact.hpp"
#include "sim/billet_surface.hpp"
#include "twin_random.hpp"

namespace billetmark::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();
const double kSqrt2 = std::sqrt(2.0);

// Random stream ids (twin_random.hpp): one per quantity.
enum Stream : std::uint64_t {
  kStreamRollerHeight = 1,
  kStreamRollerLateral = 2,
  kStreamRollerEccentricity = 3,
  kStreamRollerPhase = 4,
  kStreamGrooveAsymmetry = 5,
  kStreamPushCell = 6,
  kStreamEncoder = 7,
  kStreamManipulator = 8,
};

btVector3 toBt(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
Eigen::Vector3d toEigen(const btVector3& v) { return {v.x(), v.y(), v.z()}; }

btTransform toBt(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d& R = T.linear();
  btMatrix3x3 basis(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2));
  return btTransform(basis, toBt(T.translation()));
}

Eigen::Isometry3d toEigen(const btTransform& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const btMatrix3x3& b = t.getBasis();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = b[r][c];
  T.translation() = toEigen(t.getOrigin());
  return T;
}

void noProfileEnter(const char*) {}
void noProfileLeave() {}

/// 1D move profile: from speed v0 accelerate (a) to vp, cruise, decelerate (a) to rest, D long.
struct MoveProfile {
  double distance = 0.0, v0 = 0.0, vp = 0.0, accel = 1.0, t1 = 0.0, t2 = 0.0, total = 0.0;

  static MoveProfile trapezoid(double distance, double vmax, double accel) {
    MoveProfile p;
    p.distance = distance;
    p.accel = accel;
    p.vp = std::min(vmax, std::sqrt(accel * distance));  // triangular when too short to cruise
    p.t1 = p.vp > 0.0 ? p.vp / accel : 0.0;
    const double d_ramps = p.vp * p.vp / accel;
    p.t2 = p.t1 + (p.vp > 0.0 ? std::max(0.0, distance - d_ramps) / p.vp : 0.0);
    p.total = p.t2 + p.t1;
    return p;
  }
  static MoveProfile brake(double v0, double accel) {
    MoveProfile p;
    p.v0 = p.vp = v0;
    p.accel = accel;
    p.distance = v0 * v0 / (2.0 * accel);
    p.total = v0 / accel;
    return p;
  }
  double position(double t) const {
    if (t >= total) return distance;
    if (t < t1) return v0 * t + 0.5 * accel * t * t;
    const double s1 = v0 * t1 + 0.5 * accel * t1 * t1;
    if (t < t2) return s1 + vp * (t - t1);
    const double tau = t - t2;
    return std::min(distance, s1 + vp * (t2 - t1) + vp * tau - 0.5 * accel * tau * tau);
  }
  double speed(double t) const {
    if (t >= total) return 0.0;
    if (t < t1) return v0 + accel * t;
    if (t < t2) return vp;
    return std::max(0.0, vp - accel * (t - t2));
  }
};

}  // namespace

const char* toString(ManipulatorStatus s) {
  switch (s) {
    case ManipulatorStatus::kIdle: return "idle";
    case ManipulatorStatus::kMoving: return "moving";
    case ManipulatorStatus::kFault: return "fault";
  }
  return "?";
}

// ---- state ---------------------------------------------------------------------------------

struct Twin::Impl {
  struct Roller {
    RollerTruth truth;
    std::unique_ptr<btCollisionObject> body;  // static: moved by hand (eccentricity)
    bool awake = false;                       // near a billet: follows its motion
  };
  struct Billet {
    int id = 0;
    detail::BilletContactInfo info;  // geometry + T_body_B; the body's user pointer
    std::vector<FlawLine> flaws;
    BilletMassProperties mass;
    double head_y0 = 0.0;
    std::unique_ptr<btBoxShape> box;
    std::unique_ptr<btCompoundShape> shape;
    std::unique_ptr<btRigidBody> body;
    std::vector<PushSample> push_history;
    Eigen::Vector3d step_push_force = Eigen::Vector3d::Zero();   // pushes of the last step
    Eigen::Vector3d step_push_torque = Eigen::Vector3d::Zero();  // about the centre of mass
    Eigen::Vector3d chalk_force = Eigen::Vector3d::Zero();       // to apply next step
    Eigen::Vector3d chalk_point = Eigen::Vector3d::Zero();       // world
    bool retired = false;  // out of the physics, carried on along +Y (Twin::retireBillet)
  };
  struct PushCell {
    PushCellTruth truth;
    std::array<detail::OrnsteinUhlenbeck, 6> components;  // force x, y, z, torque x, y, z
    detail::RandomStream rng;
  };
  struct Encoder {
    EncoderConfig config;
    EncoderTruth truth;
    detail::OrnsteinUhlenbeck slip;
    detail::RandomStream rng;
    double last_along = 0.0;
  };
  struct Manipulator {
    Eigen::Vector3d arm_m = Eigen::Vector3d::Zero();  // chalk tip with the pen down, M
    Eigen::Vector3d move_start_m = Eigen::Vector3d::Zero();
    Eigen::Vector3d move_dir_m = Eigen::Vector3d::Zero();
    MoveProfile profile;
    double move_time_s = 0.0;
    bool moving = false;
    double pen = 0.0;         // extension 0..1
    double pen_target = 0.0;
    ManipulatorState state;   // everything reported; refreshed after each step
    detail::RandomStream rng;
    int open_stroke = -1;     // index into strokes, or -1
    Eigen::Vector3d last_contact_b = Eigen::Vector3d::Zero();
    bool has_last_contact = false;
    bool touched_last_step = false;  // the open stroke's previous step was in contact
    bool lifting = false;  // pen up commanded: the open stroke ends when the chalk leaves the surface
  };

  TwinConfig config;
  std::uint64_t seed = 0;
  double time_s = 0.0;
  std::int64_t steps = 0;

  // Bullet, constructed in this order and torn down in reverse by ~Impl.
  std::unique_ptr<btDefaultCollisionConfiguration> collision_config;
  std::unique_ptr<btCollisionDispatcher> dispatcher;
  std::unique_ptr<btDbvtBroadphase> broadphase;
  std::unique_ptr<btSequentialImpulseConstraintSolver> solver;
  std::unique_ptr<btDiscreteDynamicsWorld> world;
  detail::GrooveContactParams groove_params;
  std::unique_ptr<detail::GrooveContactCreateFunc> groove_func;
  std::unique_ptr<detail::GrooveShape> groove_shape;

  std::vector<Roller> rollers;
  std::vector<RollerTruth> roller_truths;
  std::vector<std::pair<double, double>> billet_spans;  // Y extent of each billet, reused per step
  double roller_omega_rad_s = 0.0;
  /// The rollers' turn angle is phase_base + omega (t - phase_t0): the speed may change.
  double roller_phase_base_rad = 0.0, roller_phase_t0_s = 0.0;
  std::vector<std::unique_ptr<Billet>> billets;
  std::vector<PushCell> cells;
  double push_rho = 0.0;
  std::vector<Encoder> encoders;
  Manipulator manip;
  std::vector<ChalkStrokeRecord> strokes;
  std::string physics_fault;  // the first billet seen off the roller table, "" while none is

  Impl(const TwinConfig& c, std::uint64_t s);
  ~Impl();

  Billet& billet(int id) {
    if (id < 0 || id >= static_cast<int>(billets.size()))
      throw std::out_of_range("billet id " + std::to_string(id) + " does not exist");
    return *billets[static_cast<std::size_t>(id)];
  }
  const Billet& billet(int id) const { return const_cast<Impl*>(this)->billet(id); }

  Eigen::Isometry3d T_world_billet(const Billet& b) const {
    return toEigen(b.body->getWorldTransform() * b.info.T_body_B);
  }
  Eigen::Isometry3d grooveAt(const RollerTruth& r, double t) const;
  /// Distance behind the head at which the billet's centre axis crosses world Y = y, given the
  /// pose (the billet is nearly parallel to Y).
  static double alongAtWorldY(const Eigen::Isometry3d& T_W_B, double y) {
    const double axis_y = -T_W_B.linear()(1, 1);  // world Y per metre of along
    return (y - T_W_B.translation().y()) / axis_y;
  }

  void updateRollers(double t_next);
  void applyPushes();
  void applyChalkForces();
  void updateEncoders();
  void updateManipulator();
  void updateChalk();
  void closeStroke();
  void recordPushHistory();
  void checkBillets();
  void doStep();
};

Twin::Impl::Impl(const TwinConfig& c, std::uint64_t s) : config(c), seed(s) {
  const std::string problems = config.validate();
  if (!problems.empty()) throw std::invalid_argument(problems);
  // Bullet's BT_PROFILE zones cost a clock read each; the twin profiles itself in bench/.
  btSetCustomEnterProfileZoneFunc(noProfileEnter);
  btSetCustomLeaveProfileZoneFunc(noProfileLeave);

  const LineConfig& line = config.line;
  const PhysicsConfig& phys = config.physics;
  collision_config = std::make_unique<btDefaultCollisionConfiguration>();
  dispatcher = std::make_unique<btCollisionDispatcher>(collision_config.get());
  broadphase = std::make_unique<btDbvtBroadphase>();
  solver = std::make_unique<btSequentialImpulseConstraintSolver>();
  world = std::make_unique<btDiscreteDynamicsWorld>(dispatcher.get(), broadphase.get(), solver.get(),
                                                    collision_config.get());
  world->setGravity(btVector3(0.0, 0.0, -phys.gravity_m_s2));
  world->setForceUpdateAllAabbs(false);  // sleeping rollers keep their AABB
  btContactSolverInfo& si = world->getSolverInfo();
  si.m_numIterations = phys.solver_iterations;
  si.m_leastSquaresResidualThreshold = phys.solver_residual_threshold;
  // Compliant contacts hold their own stiffness; split-impulse position correction only adds a
  // pass over the rows (rigid contacts keep it).
  si.m_splitImpulse = phys.contact_stiffness_n_m > 0.0 ? 0 : 1;
  // Two friction directions, and our own directions with their surface velocity kept: without
  // SOLVER_ENABLE_FRICTION_DIRECTION_CACHING Bullet ignores m_contactMotion1 (the conveyor).
  si.m_solverMode |= SOLVER_USE_2_FRICTION_DIRECTIONS | SOLVER_ENABLE_FRICTION_DIRECTION_CACHING;

  groove_params.wall_from_m = line.groove_bottom_relief_m;
  groove_params.wall_to_m = line.groove_depth_m * kSqrt2;
  groove_params.surface_speed_m_s = line.roller_surface_speed_m_s;
  groove_params.friction = phys.friction;
  groove_params.rolling_friction = phys.rolling_friction;
  groove_params.restitution = phys.restitution;
  groove_params.stiffness_n_m = phys.contact_stiffness_n_m;
  groove_params.damping_n_s_m = phys.contact_damping_n_s_m;
  groove_params.threshold_m = phys.contact_threshold_m;
  groove_params.creep_coefficient_n = phys.creep_coefficient_n;
  groove_params.end_ramp_length_m = phys.end_ramp_length_m;
  groove_params.end_ramp_depth_m = phys.end_ramp_depth_m;
  groove_params.roller_radius_m = line.roller_contact_radius_m;
  groove_params.lead_in_reach_m = phys.roller_lead_in_m;
  groove_func = std::make_unique<detail::GrooveContactCreateFunc>(&groove_params);
  detail::GrooveContactCreateFunc::registerOn(*dispatcher, *groove_func);
  groove_shape = std::make_unique<detail::GrooveShape>(groove_params);

  // Rollers, with their perturbations drawn in roller order (a prefix stays the same when the
  // line gets longer).
  const PerturbationConfig& pert = config.perturbations;
  const std::uint64_t site = pert.installation_seed.value_or(seed);
  detail::RandomStream h_rng(detail::streamSeed(site, kStreamRollerHeight));
  detail::RandomStream l_rng(detail::streamSeed(site, kStreamRollerLateral));
  detail::RandomStream e_rng(detail::streamSeed(site, kStreamRollerEccentricity));
  detail::RandomStream p_rng(detail::streamSeed(seed, kStreamRollerPhase));
  detail::RandomStream a_rng(detail::streamSeed(site, kStreamGrooveAsymmetry));
  roller_omega_rad_s = line.roller_surface_speed_m_s / line.roller_contact_radius_m;
  const std::vector<double> ys = line.rollerYs();
  rollers.resize(ys.size());
  for (std::size_t k = 0; k < ys.size(); ++k) {
    RollerTruth& t = rollers[k].truth;
    t.index = static_cast<int>(k);
    t.y_m = ys[k];
    t.height_offset_m = pert.roller_height_sigma_m * h_rng.gaussian();
    t.lateral_offset_m = pert.roller_lateral_sigma_m * l_rng.gaussian();
    t.eccentricity_m = pert.roller_eccentricity_sigma_m * std::abs(e_rng.gaussian());
    t.eccentricity_phase_rad = 2.0 * kPi * p_rng.uniform();
    t.groove_asymmetry_rad = pert.groove_asymmetry_sigma_rad * a_rng.gaussian();
    rollers[k].body = std::make_unique<btCollisionObject>();
    btCollisionObject& body = *rollers[k].body;
    body.setCollisionShape(groove_shape.get());
    body.setUserIndex(detail::kBodyRoller);
    body.setWorldTransform(toBt(grooveAt(t, 0.0)));
    world->addCollisionObject(&body, btBroadphaseProxy::StaticFilter,
                              btBroadphaseProxy::AllFilter ^ btBroadphaseProxy::StaticFilter);
    // Asleep: Bullet does not refresh its AABB each step (setForceUpdateAllAabbs(false));
    // updateRollers does when it moves the roller.
    body.forceActivationState(ISLAND_SLEEPING);
    roller_truths.push_back(t);
  }

  // Cleaning-section push cells.
  const double section = line.cleaning_end_y_m - line.cleaning_start_y_m;
  const int n_cells = std::max(1, static_cast<int>(std::ceil(section / pert.push_correlation_length_m - 1e-9)));
  push_rho = std::exp(-phys.time_step_s / pert.push_correlation_time_s);
  for (int i = 0; i < n_cells; ++i) {
    PushCell cell;
    cell.truth.start_y_m = line.cleaning_start_y_m + section * i / n_cells;
    cell.truth.end_y_m = line.cleaning_start_y_m + section * (i + 1) / n_cells;
    cell.truth.centre_y_m = 0.5 * (cell.truth.start_y_m + cell.truth.end_y_m);
    cell.rng = detail::RandomStream(detail::streamSeed(seed, kStreamPushCell, static_cast<std::uint64_t>(i)));
    for (int j = 0; j < 6; ++j)
      cell.components[static_cast<std::size_t>(j)].start(
          j < 3 ? pert.push_force_sigma_n[j] : pert.push_torque_sigma_nm[j - 3], cell.rng);
    for (int j = 0; j < 3; ++j) {
      cell.truth.force_n[j] = cell.components[static_cast<std::size_t>(j)].value;
      cell.truth.torque_nm[j] = cell.components[static_cast<std::size_t>(j + 3)].value;
    }
    cells.push_back(std::move(cell));
  }

  for (std::size_t k = 0; k < config.encoders.size(); ++k) {
    Encoder e;
    e.config = config.encoders[k];
    e.rng = detail::RandomStream(detail::streamSeed(seed, kStreamEncoder, k));
    e.slip.start(e.config.slip_sigma, e.rng);
    e.truth.slip_now = e.config.slip_fraction + e.slip.value;
    encoders.push_back(std::move(e));
  }

  manip.rng = detail::RandomStream(detail::streamSeed(seed, kStreamManipulator));
  manip.arm_m = config.manipulator.home_m;
  manip.state.commanded_target_m = manip.state.actual_target_m = manip.arm_m;
  updateManipulator();
  updateChalk();
}

Twin::Impl::~Impl() {
  if (world) {
    for (auto& b : billets)
      if (!b->retired) world->removeRigidBody(b->body.get());
    for (auto& r : rollers) world->removeCollisionObject(r.body.get());
  }
  world.reset();
  solver.reset();
  broadphase.reset();
  dispatcher.reset();
  collision_config.reset();
}

Eigen::Isometry3d Twin::Impl::grooveAt(const RollerTruth& r, double t) const {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const double turned = roller_phase_base_rad + roller_omega_rad_s * (t - roller_phase_t0_s);
  const double bob = r.eccentricity_m * std::cos(turned + r.eccentricity_phase_rad);
  T.translation() = Eigen::Vector3d(r.lateral_offset_m, r.y_m, config.line.pass_line_z_m + r.height_offset_m + bob);
  // Turning the 90 degree V by -asymmetry / 2 about +Y steepens the +X wall by asymmetry / 2.
  T.linear() = Eigen::AngleAxisd(-0.5 * r.groove_asymmetry_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return T;
}

// ---- one step --------------------------------------------------------------------------------

void Twin::Impl::updateRollers(double t_next) {
  // Rollers under a billet (with a margin) follow their eccentric motion; the others are left
  // where they were until a billet comes near. A roller is a static object: its bob (about
  // 0.2 Hz) is quasi-static, so the contact sees it as a change of position, not of velocity.
  const double margin = config.physics.roller_wake_margin_m;
  std::vector<std::pair<double, double>>& spans = billet_spans;
  spans.clear();
  for (const auto& b : billets) {
    if (b->retired) continue;
    const Eigen::Isometry3d T = T_world_billet(*b);
    const double y_head = T.translation().y();
    const double y_tail = (T * Eigen::Vector3d(0.0, -b->info.geometry.length_m, 0.0)).y();
    spans.emplace_back(std::min(y_head, y_tail) - margin, std::max(y_head, y_tail) + margin);
  }
  for (Roller& r : rollers) {
    bool near = false;
    for (const auto& s : spans) near = near || (r.truth.y_m >= s.first && r.truth.y_m <= s.second);
    const bool moves = r.truth.eccentricity_m != 0.0;
    if (near && (moves || !r.awake)) {
      r.body->setWorldTransform(toBt(grooveAt(r.truth, t_next)));
      world->updateSingleAabb(r.body.get());
    }
    r.awake = near;
  }
}

void Twin::Impl::applyPushes() {
  const PerturbationConfig& pert = config.perturbations;
  for (auto& b : billets) {
    b->step_push_force.setZero();
    b->step_push_torque.setZero();
  }
  if (!pert.pushesOn()) return;
  for (PushCell& cell : cells) {
    for (int j = 0; j < 6; ++j)
      cell.components[static_cast<std::size_t>(j)].advance(
          j < 3 ? pert.push_force_sigma_n[j] : pert.push_torque_sigma_nm[j - 3], push_rho, cell.rng);
    for (int j = 0; j < 3; ++j) {
      cell.truth.force_n[j] = cell.components[static_cast<std::size_t>(j)].value;
      cell.truth.torque_nm[j] = cell.components[static_cast<std::size_t>(j + 3)].value;
    }
    cell.truth.billet_id = -1;
    for (auto& b : billets) {
      if (b->retired) continue;
      const Eigen::Isometry3d T = T_world_billet(*b);
      const double along = alongAtWorldY(T, cell.truth.centre_y_m);
      if (along < 0.0 || along > b->info.geometry.length_m) continue;
      const BilletGeometry& g = b->info.geometry;
      const Eigen::Vector3d axis_b = sectionMap(g, along).toDeformed(centreAxisOffset(g) + Eigen::Vector3d(0.0, -along, 0.0));
      const Eigen::Vector3d at = T * axis_b;
      const Eigen::Vector3d com = toEigen(b->body->getCenterOfMassPosition());
      b->body->applyForce(toBt(cell.truth.force_n), toBt(at - com));
      b->body->applyTorque(toBt(cell.truth.torque_nm));
      b->step_push_force += cell.truth.force_n;
      b->step_push_torque += cell.truth.torque_nm + (at - com).cross(cell.truth.force_n);
      cell.truth.billet_id = b->id;
      break;
    }
  }
}

void Twin::Impl::applyChalkForces() {
  for (auto& b : billets) {
    if (b->retired || b->chalk_force.isZero()) continue;
    const Eigen::Vector3d com = toEigen(b->body->getCenterOfMassPosition());
    b->body->applyForce(toBt(b->chalk_force), toBt(b->chalk_point - com));
  }
}

void Twin::Impl::updateEncoders() {
  for (Encoder& e : encoders) {
    const Eigen::Vector3d station(0.0, e.config.y_m, config.line.pass_line_z_m);
    int under = -1;
    double along = 0.0;
    for (const auto& b : billets) {
      if (b->retired) continue;
      const Eigen::Isometry3d T = T_world_billet(*b);
      const double a = -(T.inverse() * station).y();
      if (a >= 0.0 && a <= b->info.geometry.length_m) {
        under = b->id;
        along = a;
        break;
      }
    }
    // The wheel engages on the first step a billet is under it and rolls with its surface.
    if (under >= 0 && under == e.truth.billet_id) {
      const double billet_travel = along - e.last_along;
      const EncoderConfig& c = e.config;
      if (billet_travel != 0.0 && c.slip_sigma > 0.0)
        e.slip.advance(c.slip_sigma, std::exp(-std::abs(billet_travel) / c.slip_correlation_length_m), e.rng);
      e.truth.slip_now = c.slip_fraction + e.slip.value;
      const double wheel = billet_travel * (1.0 - e.truth.slip_now);
      e.truth.billet_travel_m += billet_travel;
      e.truth.wheel_travel_m += wheel;
      e.truth.counts += wheel * c.countsPerMetre();
    }
    e.truth.billet_id = under;
    e.last_along = along;
  }
}

void Twin::Impl::updateManipulator() {
  const ManipulatorConfig& mc = config.manipulator;
  const double dt = config.physics.time_step_s;
  Manipulator& m = manip;
  double speed = 0.0;
  if (m.moving) {
    m.move_time_s += dt;
    m.arm_m = m.move_start_m + m.move_dir_m * m.profile.position(m.move_time_s);
    speed = m.profile.speed(m.move_time_s);
    if (m.move_time_s >= m.profile.total) {
      m.arm_m = m.move_start_m + m.move_dir_m * m.profile.distance;
      m.moving = false;
      speed = 0.0;
    }
  }
  if (m.pen != m.pen_target) {
    const double rate = dt / mc.pen_time_s;
    m.pen = m.pen < m.pen_target ? std::min(m.pen_target, m.pen + rate) : std::max(m.pen_target, m.pen - rate);
  }
  ManipulatorState& s = m.state;
  s.velocity_m_s = m.move_dir_m * speed;
  s.pen_extension = m.pen;
  s.tool_tip_m = m.arm_m - mc.tool_axis_in_m * (mc.pen_lift_m * (1.0 - m.pen));
  s.tool_tip_world = mc.T_world_M * s.tool_tip_m;
  if (s.status != ManipulatorStatus::kFault)
    s.status = (m.moving || m.pen != m.pen_target) ? ManipulatorStatus::kMoving : ManipulatorStatus::kIdle;
}

void Twin::Impl::updateChalk() {
  const ManipulatorConfig& mc = config.manipulator;
  ManipulatorState& s = manip.state;
  ChalkContact c;
  c.gap_m = kInf;
  const Eigen::Vector3d axis_w = mc.T_world_M.linear() * mc.tool_axis_in_m;
  // Cast from behind the holder's full travel so a compressed chalk is still found.
  const double back = mc.chalk_travel_m + 0.05;
  const Eigen::Vector3d origin_w = s.tool_tip_world - axis_w * back;
  double best_t = kInf;
  for (const auto& b : billets) {
    b->chalk_force.setZero();
    if (b->retired) continue;
    const Eigen::Isometry3d T = T_world_billet(*b);
    const Eigen::Isometry3d T_B_W = T.inverse();
    const auto hit = raycastBillet(b->info.geometry, T_B_W * origin_w, T_B_W.linear() * axis_w);
    if (!hit || hit->t >= best_t) continue;
    best_t = hit->t;
    c = ChalkContact{};
    c.billet_id = b->id;
    if (hit->origin_inside) {  // the holder itself is in the billet
      c.touching = c.bottomed_out = true;
      c.compression_m = back;
      c.point_world = origin_w;
      c.point_billet = T_B_W * origin_w;
    } else {
      const double s_surface = hit->t - back;  // surface position along the axis from the free tip
      c.point_billet = hit->point_b;
      c.point_world = T * hit->point_b;
      c.touching = s_surface <= 0.0;
      c.compression_m = std::max(0.0, -s_surface);
      c.bottomed_out = c.compression_m > mc.chalk_travel_m;
      c.gap_m = c.touching ? 0.0 : s_surface;
    }
  }
  if (c.touching) {
    c.force_n = mc.chalk_preload_n + mc.chalk_stiffness_n_m * std::min(c.compression_m, mc.chalk_travel_m);
    if (mc.chalk_pushes_billet) {
      Billet& b = billet(c.billet_id);
      b.chalk_force = axis_w * c.force_n;
      b.chalk_point = c.point_world;
    }
  }
  s.chalk = c;

  // Strokes: while the pen is commanded down, contact points go to the open stroke on this billet.
  if (manip.open_stroke < 0) return;
  ChalkStrokeRecord* rec = &strokes[static_cast<std::size_t>(manip.open_stroke)];
  if (c.touching && rec->billet_id >= 0 && rec->billet_id != c.billet_id) {
    const int flaw = rec->stroke.flaw_id;
    const bool lifting = manip.lifting;  // the next billet's part of a lifting stroke ends as it does
    closeStroke();
    manip.lifting = lifting;
    ChalkStrokeRecord next;
    next.stroke.flaw_id = flaw;
    next.stroke.width_m = mc.chalk_width_m;
    next.start_time_s = time_s;
    strokes.push_back(next);
    manip.open_stroke = static_cast<int>(strokes.size()) - 1;
    rec = &strokes.back();
  }
  rec->end_time_s = time_s;
  if (c.touching) {
    rec->billet_id = c.billet_id;
    ++rec->touching_steps;
    if (c.bottomed_out) ++rec->bottomed_out_steps;
    rec->max_compression_m = std::max(rec->max_compression_m, c.compression_m);
    std::vector<Eigen::Vector3d>& pts = rec->stroke.points;
    if (pts.empty() || (c.point_billet - pts.back()).norm() >= mc.chalk_point_spacing_m) {
      // The chalk is dragged over the surface between two steps in contact. On a fast line a
      // step moves it further than the spacing: the line drawn between goes in as points too.
      const double spacing = mc.chalk_point_spacing_m;
      const double gap = pts.empty() ? 0.0 : (c.point_billet - pts.back()).norm();
      if (manip.touched_last_step && spacing > 0.0 && gap > 2.0 * spacing) {
        const int n = static_cast<int>(std::ceil(gap / spacing));
        const Eigen::Vector3d from = pts.back();
        for (int k = 1; k < n; ++k) pts.push_back(from + (c.point_billet - from) * (static_cast<double>(k) / n));
      }
      pts.push_back(c.point_billet);
      manip.has_last_contact = false;
    } else {
      manip.last_contact_b = c.point_billet;
      manip.has_last_contact = true;
    }
  } else if (manip.pen >= 1.0) {
    ++rec->missed_steps;
  }
  manip.touched_last_step = c.touching;
  // After pen up the chalk stays on the surface until the tip has retracted past it (its
  // holder's compression): the line ends there, not at the command.
  if (manip.lifting && (!c.touching || manip.pen <= 0.0)) closeStroke();
}

void Twin::Impl::closeStroke() {
  if (manip.open_stroke < 0) return;
  ChalkStrokeRecord& rec = strokes[static_cast<std::size_t>(manip.open_stroke)];
  if (manip.has_last_contact) rec.stroke.points.push_back(manip.last_contact_b);  // end exactly
  manip.has_last_contact = false;
  manip.touched_last_step = false;
  manip.lifting = false;
  rec.open = false;
  rec.end_time_s = time_s;
  manip.open_stroke = -1;
}

void Twin::Impl::recordPushHistory() {
  const int every = config.perturbations.push_history_every_steps;
  if (every <= 0 || !config.perturbations.pushesOn() || steps % every != 0) return;
  for (auto& b : billets) b->push_history.push_back({time_s, b->step_push_force, b->step_push_torque});
}

void Twin::Impl::doStep() {
  const double dt = config.physics.time_step_s;
  updateRollers(time_s + dt);
  applyPushes();
  applyChalkForces();
  world->stepSimulation(dt, 0);  // maxSubSteps 0: exactly one internal step of dt
  for (auto& b : billets) {
    if (!b->retired) continue;
    btTransform T = b->body->getWorldTransform();
    T.getOrigin() += btVector3(0.0, groove_params.surface_speed_m_s * dt, 0.0);
    b->body->setWorldTransform(T);
  }
  ++steps;
  time_s = static_cast<double>(steps) * dt;
  updateEncoders();
  updateManipulator();
  updateChalk();
  recordPushHistory();
  checkBillets();
}

void Twin::Impl::checkBillets() {
  if (!physics_fault.empty()) return;
  for (const auto& b : billets) {
    if (b->retired) continue;
    // A billet whose centre lies over the roller table rests in its grooves: its centre within
    // a width of the pass line's axis. Beyond the table's ends it may tip off, as on the plant.
    const btVector3 c = b->body->getCenterOfMassPosition();
    const double w = b->info.geometry.width_m;
    const bool finite = std::isfinite(c.x()) && std::isfinite(c.y()) && std::isfinite(c.z());
    if (finite && (c.y() < config.line.first_roller_y_m || c.y() > config.line.last_roller_y_m)) continue;
    const double dz = c.z() - config.line.pass_line_z_m;
    if (finite && std::abs(c.x()) < w && dz > -w && dz < 2.0 * w) continue;
    std::ostringstream m;
    m << "the twin's billet " << b->id << " left the roller table at t = " << time_s << " s: its centre is at (x "
      << c.x() << ", y " << c.y() << ", z " << dz << " m from the pass line): thrown off or fallen through, the scenario's "
      << "bow, twist or perturbations go beyond what the groove contact holds";
    physics_fault = m.str();
    return;
  }
}

// ---- Twin ------------------------------------------------------------------------------------

Twin::Twin(const TwinConfig& config, std::uint64_t seed) : impl_(std::make_unique<Impl>(config, seed)) {}
Twin::~Twin() = default;
Twin::Twin(Twin&&) noexcept = default;
Twin& Twin::operator=(Twin&&) noexcept = default;

const TwinConfig& Twin::config() const { return impl_->config; }
std::uint64_t Twin::seed() const { return impl_->seed; }

int Twin::addBillet(const BilletGeometry& geometry, std::vector<FlawLine> flaws, double head_y_m) {
  Impl& im = *impl_;
  std::string problems = validateBillet(geometry, im.config.line);
  const std::string flaw_problems = validateFlaws(flaws, geometry);
  if (!flaw_problems.empty()) problems += (problems.empty() ? "" : "; ") + flaw_problems;
  if (!std::isfinite(head_y_m)) problems += (problems.empty() ? "" : "; ") + std::string("head_y_m must be finite");
  if (!problems.empty()) throw std::invalid_argument(problems);

  auto b = std::make_unique<Impl::Billet>();
  b->id = static_cast<int>(im.billets.size());
  b->info.geometry = geometry;
  b->flaws = std::move(flaws);
  b->mass = billetMassProperties(geometry);
  b->head_y0 = head_y_m;
  b->info.T_body_B = btTransform(btMatrix3x3::getIdentity(), toBt(-b->mass.centroid_in_b));

  // Shape for the broadphase and for billet-to-billet contact: the sharp straight section as a
  // box turned 45 degrees about the axis, grown by the bow and twist so it bounds the billet.
  const double h = 0.5 * geometry.width_m;
  const double grow = std::abs(geometry.bow_m) + h * std::abs(geometry.twist_rad_per_m * geometry.length_m);
  b->box = std::make_unique<btBoxShape>(btVector3(h + grow, 0.5 * geometry.length_m, h + grow));
  b->shape = std::make_unique<btCompoundShape>(false, 1);
  const Eigen::Vector3d box_centre_b = centreAxisOffset(geometry) + Eigen::Vector3d(0.0, -0.5 * geometry.length_m, 0.0);
  btTransform child(btQuaternion(btVector3(0, 1, 0), 0.25 * kPi), toBt(box_centre_b - b->mass.centroid_in_b));
  b->shape->addChildShape(child, b->box.get());

  btRigidBody::btRigidBodyConstructionInfo ci(b->mass.mass_kg, nullptr, b->shape.get(), toBt(b->mass.inertia_kg_m2));
  ci.m_friction = std::sqrt(im.config.physics.billet_billet_friction);  // Bullet multiplies the two
  ci.m_restitution = 0.0;
  b->body = std::make_unique<btRigidBody>(ci);
  b->body->setUserIndex(detail::kBodyBillet);
  b->body->setUserPointer(&b->info);
  b->body->setActivationState(DISABLE_DEACTIVATION);

  // Seat: the lower faces on the walls of the highest groove under the billet, plus clearance.
  const double ridge_above_apex = kSqrt2 * geometry.width_m;
  double lift = -kInf;
  for (const auto& r : im.rollers) {
    const RollerTruth& t = r.truth;
    if (t.y_m > head_y_m || t.y_m < head_y_m - geometry.length_m) continue;
    const Eigen::Isometry3d G = im.grooveAt(t, im.time_s);
    const double tilt = std::abs(0.5 * t.groove_asymmetry_rad) * im.groove_params.wall_to_m;
    lift = std::max(lift, G.translation().z() - im.config.line.pass_line_z_m + std::abs(t.lateral_offset_m) + tilt);
  }
  if (!std::isfinite(lift)) lift = 0.0;
  Eigen::Isometry3d T_W_B = Eigen::Isometry3d::Identity();
  // A twisted billet starts turned about its axis by half its twist, so that its sections lie
  // within +-half the twist of the groove's and it settles onto the walls instead of landing on
  // the corners of its far end (raised by what the turned sections need).
  const double pre_roll = -0.5 * geometry.twist_rad_per_m * geometry.length_m;
  if (pre_roll != 0.0) {
    const Eigen::Vector3d c = centreAxisOffset(geometry);
    T_W_B.linear() = Eigen::AngleAxisd(pre_roll, Eigen::Vector3d::UnitY()).toRotationMatrix();
    T_W_B.translation() = c - T_W_B.linear() * c;
    lift += geometry.width_m * std::sin(std::abs(pre_roll));
  }
  // A bowed billet's sections sit up to the bow off the chord across a groove: on a 90-degree
  // groove each mm across takes a mm of lift to clear the wall, so it starts that much higher.
  lift += std::abs(geometry.bow_m);
  T_W_B.translation() += Eigen::Vector3d(0.0, head_y_m, im.config.line.pass_line_z_m + ridge_above_apex + lift +
                                                            im.config.physics.initial_clearance_m);
  const btTransform T_W_body = toBt(T_W_B) * b->info.T_body_B.inverse();
  b->body->setWorldTransform(T_W_body);
  b->body->setInterpolationWorldTransform(T_W_body);
  if (im.config.physics.billet_starts_at_line_speed) {
    const btVector3 v(0.0, im.groove_params.surface_speed_m_s, 0.0);
    b->body->setLinearVelocity(v);
    b->body->setInterpolationLinearVelocity(v);
  }
  im.world->addRigidBody(b->body.get());
  im.billets.push_back(std::move(b));
  return im.billets.back()->id;
}

int Twin::billetCount() const { return static_cast<int>(impl_->billets.size()); }
const BilletGeometry& Twin::billetGeometry(int id) const { return impl_->billet(id).info.geometry; }
const std::vector<FlawLine>& Twin::billetFlaws(int id) const { return impl_->billet(id).flaws; }
double Twin::billetMassKg(int id) const { return impl_->billet(id).mass.mass_kg; }
Eigen::Isometry3d Twin::billetPose(int id) const { return impl_->T_world_billet(impl_->billet(id)); }

BilletVelocity Twin::billetVelocity(int id) const {
  const Impl::Billet& b = impl_->billet(id);
  if (b.retired) return {Eigen::Vector3d(0.0, impl_->groove_params.surface_speed_m_s, 0.0), Eigen::Vector3d::Zero()};
  return {toEigen(b.body->getLinearVelocity()), toEigen(b.body->getAngularVelocity())};
}

void Twin::retireBillet(int id) {
  Impl& im = *impl_;
  Impl::Billet& b = im.billet(id);
  if (b.retired) return;
  if (im.manip.lifting && im.manip.open_stroke >= 0 &&
      im.strokes[static_cast<std::size_t>(im.manip.open_stroke)].billet_id == id)
    im.closeStroke();  // the chalk leaving the surface: its line ends here
  if (im.manip.open_stroke >= 0 && im.strokes[static_cast<std::size_t>(im.manip.open_stroke)].billet_id == id)
    throw std::logic_error("billet " + std::to_string(id) + " cannot be retired while the chalk draws on it");
  im.world->removeRigidBody(b.body.get());
  b.retired = true;
  b.chalk_force.setZero();
}

bool Twin::billetRetired(int id) const { return impl_->billet(id).retired; }

double Twin::billetTravel(int id) const {
  const Impl::Billet& b = impl_->billet(id);
  return impl_->T_world_billet(b).translation().y() - b.head_y0;
}

std::vector<FlawLineWorld> Twin::flawLinesWorld(int id) const {
  const Impl::Billet& b = impl_->billet(id);
  const Eigen::Isometry3d T = impl_->T_world_billet(b);
  const BilletGeometry& g = b.info.geometry;
  std::vector<FlawLineWorld> out;
  for (const FlawLine& f : b.flaws) {
    FlawLineWorld w;
    w.flaw_id = f.id;
    w.start_world = T * deformBilletPoint(g, facePointStraight(g, f.face, f.across_m, f.start_m));
    w.end_world = T * deformBilletPoint(g, facePointStraight(g, f.face, f.across_m, f.start_m + f.length_m));
    out.push_back(w);
  }
  return out;
}

Eigen::Vector3d Twin::billetPointWorld(int id, const Eigen::Vector3d& p_b) const {
  return impl_->T_world_billet(impl_->billet(id)) * p_b;
}

void Twin::step() { impl_->doStep(); }

const std::string& Twin::physicsFault() const { return impl_->physics_fault; }

void Twin::setRollerSurfaceSpeed(double speed_m_s) {
  if (!std::isfinite(speed_m_s) || speed_m_s < 0.0)
    throw std::invalid_argument("roller surface speed must be finite and >= 0, got " + std::to_string(speed_m_s));
  Impl& im = *impl_;
  im.roller_phase_base_rad += im.roller_omega_rad_s * (im.time_s - im.roller_phase_t0_s);
  im.roller_phase_t0_s = im.time_s;
  im.roller_omega_rad_s = speed_m_s / im.config.line.roller_contact_radius_m;
  im.groove_params.surface_speed_m_s = speed_m_s;
}

double Twin::rollerSurfaceSpeed() const { return impl_->groove_params.surface_speed_m_s; }

void Twin::stepFor(double seconds) {
  const double dt = impl_->config.physics.time_step_s;
  const auto n = static_cast<std::int64_t>(std::ceil(seconds / dt - 1e-9));
  for (std::int64_t i = 0; i < n; ++i) impl_->doStep();
}

TwinRunResult Twin::run() {
  Impl& im = *impl_;
  TwinRunResult r;
  const double travel = im.config.travel_m;
  if (im.billets.empty()) {
    r.message = "no billets to run";
    return r;
  }
  const double t0 = im.time_s;
  const std::int64_t s0 = im.steps;
  auto done = [&] {
    for (int i = 0; i < billetCount(); ++i)
      if (billetTravel(i) < travel) return false;
    return true;
  };
  while (!done()) {
    if (im.time_s - t0 >= im.config.max_run_time_s) {
      r.message = "max_run_time_s (" + std::to_string(im.config.max_run_time_s) + " s) passed before every billet travelled travel_m";
      break;
    }
    im.doStep();
  }
  r.completed = done();
  r.steps = im.steps - s0;
  r.time_s = im.time_s - t0;
  return r;
}

double Twin::timeS() const { return impl_->time_s; }
std::int64_t Twin::stepCount() const { return impl_->steps; }

int Twin::numEncoders() const { return static_cast<int>(impl_->encoders.size()); }

std::uint32_t Twin::encoderCount(int k) const {
  const Impl::Encoder& e = impl_->encoders.at(static_cast<std::size_t>(k));
  const auto whole = static_cast<std::int64_t>(std::floor(e.truth.counts));
  // Modular: a count below the initial value wraps down through 2^32, one above it up.
  return static_cast<std::uint32_t>(static_cast<std::uint64_t>(e.config.initial_count) +
                                    static_cast<std::uint64_t>(whole));
}

EncoderTruth Twin::encoderTruth(int k) const { return impl_->encoders.at(static_cast<std::size_t>(k)).truth; }

std::string Twin::moveTo(const Eigen::Vector3d& target, double speed_m_s, MoveRefusal* refusal) {
  Impl& im = *impl_;
  const ManipulatorConfig& mc = im.config.manipulator;
  Impl::Manipulator& m = im.manip;
  auto refuse = [&](MoveRefusal why, std::string message) {
    if (refusal != nullptr) *refusal = why;
    return message;
  };
  if (m.state.status == ManipulatorStatus::kFault) return refuse(MoveRefusal::kFault, "in fault: " + m.state.fault);
  if (m.moving) return refuse(MoveRefusal::kBusy, "busy: a move is in progress");
  if (!std::isfinite(speed_m_s) || speed_m_s <= 0.0) return refuse(MoveRefusal::kBadRequest, "speed must be > 0 m/s");
  if (!target.allFinite()) return refuse(MoveRefusal::kBadRequest, "target must be finite");
  if ((target.array() < mc.workspace_min_m.array()).any() || (target.array() > mc.workspace_max_m.array()).any()) {
    m.state.status = ManipulatorStatus::kFault;
    m.state.fault = "target outside the workspace";
    return refuse(MoveRefusal::kOutsideWorkspace, m.state.fault);
  }
  if (refusal != nullptr) *refusal = MoveRefusal::kNone;
  const Eigen::Vector3d error(im.manip.rng.gaussian(), im.manip.rng.gaussian(), im.manip.rng.gaussian());
  m.state.commanded_target_m = target;
  m.state.actual_target_m = target + mc.repeatability_sigma_m * error;
  ++m.state.moves_accepted;
  const Eigen::Vector3d delta = m.state.actual_target_m - m.arm_m;
  const double distance = delta.norm();
  m.move_start_m = m.arm_m;
  m.move_dir_m = distance > 0.0 ? Eigen::Vector3d(delta / distance) : Eigen::Vector3d::Zero();
  m.profile = MoveProfile::trapezoid(distance, std::min(speed_m_s, mc.max_speed_m_s), mc.max_acceleration_m_s2);
  m.move_time_s = 0.0;
  m.moving = distance > 0.0;
  m.state.status = ManipulatorStatus::kMoving;
  if (!m.moving && m.pen == m.pen_target) m.state.status = ManipulatorStatus::kIdle;
  return "";
}

void Twin::penDown(int flaw_id) {
  Impl& im = *impl_;
  Impl::Manipulator& m = im.manip;
  if (m.state.status == ManipulatorStatus::kFault) return;  // a faulted arm does not mark
  m.pen_target = 1.0;
  m.state.pen_down_commanded = true;
  if (m.state.status != ManipulatorStatus::kFault) m.state.status = ManipulatorStatus::kMoving;
  // Another flaw's line while the last one's chalk is still leaving (a caller that names its
  // flaws; the line's HAL names none, and waits for the pen to be up).
  if (m.open_stroke >= 0 && m.lifting && im.strokes[static_cast<std::size_t>(m.open_stroke)].stroke.flaw_id != flaw_id)
    im.closeStroke();
  m.lifting = false;
  if (m.open_stroke >= 0) return;  // already down (or still on the surface): the stroke goes on
  ChalkStrokeRecord rec;
  rec.stroke.flaw_id = flaw_id;
  rec.stroke.width_m = im.config.manipulator.chalk_width_m;
  rec.start_time_s = rec.end_time_s = im.time_s;
  im.strokes.push_back(rec);
  m.open_stroke = static_cast<int>(im.strokes.size()) - 1;
}

void Twin::penUp() {
  Impl& im = *impl_;
  im.manip.pen_target = 0.0;
  im.manip.state.pen_down_commanded = false;
  if (im.manip.state.status != ManipulatorStatus::kFault && im.manip.pen != 0.0)
    im.manip.state.status = ManipulatorStatus::kMoving;
  // The stroke stays open while the chalk is still on the surface (updateChalk closes it).
  if (im.manip.open_stroke >= 0) im.manip.lifting = true;
}

void Twin::stopMotion() {
  Impl::Manipulator& m = impl_->manip;
  if (!m.moving) return;
  const double v = m.profile.speed(m.move_time_s);
  m.move_start_m = m.arm_m;
  m.profile = MoveProfile::brake(v, impl_->config.manipulator.max_acceleration_m_s2);
  m.move_time_s = 0.0;
  m.moving = v > 0.0;
  const Eigen::Vector3d stop = m.move_start_m + m.move_dir_m * m.profile.distance;
  m.state.commanded_target_m = m.state.actual_target_m = stop;
}

void Twin::clearFault() {
  Impl::Manipulator& m = impl_->manip;
  if (m.state.status != ManipulatorStatus::kFault) return;
  m.state.status = (m.moving || m.pen != m.pen_target) ? ManipulatorStatus::kMoving : ManipulatorStatus::kIdle;
}

ManipulatorStatus Twin::manipulatorStatus() const { return impl_->manip.state.status; }
ManipulatorState Twin::manipulatorState() const { return impl_->manip.state; }
const std::vector<ChalkStrokeRecord>& Twin::chalkStrokes() const { return impl_->strokes; }

const std::vector<RollerTruth>& Twin::rollers() const { return impl_->roller_truths; }

Eigen::Isometry3d Twin::rollerGroovePose(int k) const {
  return impl_->grooveAt(impl_->roller_truths.at(static_cast<std::size_t>(k)), impl_->time_s);
}

std::vector<PushCellTruth> Twin::pushCells() const {
  std::vector<PushCellTruth> out;
  for (const auto& c : impl_->cells) out.push_back(c.truth);
  return out;
}

const std::vector<PushSample>& Twin::pushHistory(int billet_id) const {
  return impl_->billet(billet_id).push_history;
}

}  // namespace billetmark::sim
