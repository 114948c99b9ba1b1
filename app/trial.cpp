#include "trial.hpp"

#include <malloc.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <random>
#include <sstream>
#include <vector>

#include "hal/session.hpp"
#include "pipeline/geometry.hpp"
#include "render/billet_surface.hpp"
#include "render/vtk_export.hpp"
#include "scenarios/scenario.hpp"
#include "sim/twin_config.hpp"

namespace billetmark::app {
namespace {

constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;
/// A billet whose tail is this far past the chalk leaves the twin's physics (Twin::retireBillet):
/// beyond where the audit keeps its poses (hal::SimLine), and beyond every station, encoder and
/// camera.
constexpr double kRetirePastChalkM = hal::SimLine::kAuditMarginM + 2.0;
/// A reported flaw, or a rejected candidate, is the true flaw's when on its billet and face,
/// within this across the face, and its extent along meets the true one's widened by
/// kMatchAlongMm, mm; a reported flaw's start also lies within kMatchAlongMm plus
/// kMatchAlongShare of the true start's distance from the head of it. Along the travel a report
/// may be off by what E1's wheel slipped (up to that share), and the audit shows that as the
/// chalk's start and end offsets, not as a flaw missed. Of several reported flaws, the one whose
/// start is nearest is the match; the others are false detections.
constexpr double kMatchAcrossMm = 5.0;
constexpr double kMatchAlongMm = 30.0;
constexpr double kMatchAlongShare = 0.02;
/// Random flaws on one billet lie at least this far apart along it, m.
constexpr double kFlawClearanceM = 0.35;

/// Steps the twin until the manipulator is idle (or `max_s` passed).
void waitIdle(sim::Twin& t, double max_s) {
  const double t0 = t.timeS();
  while (t.manipulatorStatus() == sim::ManipulatorStatus::kMoving && t.timeS() - t0 < max_s) t.stepFor(0.01);
}

/// Centroid (pixels) of what became brighter between two intensity images, weighted by the
/// increase; false when nothing did.
bool newBrightBlob(const std::vector<std::uint8_t>& before, const std::vector<std::uint8_t>& after, int width,
                   int min_increase, double& u, double& v) {
  double sw = 0, su = 0, sv = 0;
  for (size_t i = 0; i < after.size() && i < before.size(); ++i) {
    const int d = static_cast<int>(after[i]) - static_cast<int>(before[i]);
    if (d < min_increase) continue;
    sw += d;
    su += d * static_cast<double>(i % static_cast<size_t>(width));
    sv += d * static_cast<double>(i / static_cast<size_t>(width));
  }
  if (sw <= 0) return false;
  u = su / sw;
  v = sv / sw;
  return true;
}

/// The 3D point of pixel (u, v): a plane fitted to the valid depth around it, cut by its ray.
bool pointFromDepth(const render::DepthCapture& c, double u, double v, const CalibrationProcedure& proc,
                    Eigen::Vector3d& out) {
  // The depth points of a window around the dot (9 x 9 by default, about 3.5 mm). One speckle
  // outlier or flying pixel among them would tilt a least-squares plane past the flatness check
  // and lose the dot: points farther than the depth gate (3 mm) from the window's median go first
  // (the window spans under 2.5 mm of depth on a face at 45 degrees), then those off the first
  // plane by more than three times its RMS (and the residual gate, 0.5 mm).
  const int uc = static_cast<int>(std::lround(u)), vc = static_cast<int>(std::lround(v));
  const int h = proc.dot_window_half_px;
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(static_cast<size_t>((2 * h + 1) * (2 * h + 1)));
  for (int dv = -h; dv <= h; ++dv) {
    for (int du = -h; du <= h; ++du) {
      Eigen::Vector3d p;
      if (c.pointAt(uc + du, vc + dv, p)) pts.push_back(p);
    }
  }
  if (pts.size() < 10) return false;
  std::vector<double> z;
  z.reserve(pts.size());
  for (const Eigen::Vector3d& p : pts) z.push_back(p.z());
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  const double z_med = z[z.size() / 2];
  std::vector<Eigen::Vector3d> near;
  near.reserve(pts.size());
  for (const Eigen::Vector3d& p : pts) {
    if (std::abs(p.z() - z_med) <= proc.dot_depth_gate_m) near.push_back(p);
  }
  pipeline::PlaneAccumulator first;
  for (const Eigen::Vector3d& p : near) first.add(p);
  pipeline::Plane pl;
  if (first.n < 10 || !first.fit(pl)) return false;
  double ss = 0.0;
  for (const Eigen::Vector3d& p : near) ss += std::pow(pl.normal.dot(p) + pl.offset_m, 2);
  const double gate = std::max(proc.dot_residual_gate_m, 3.0 * std::sqrt(ss / first.n));
  pipeline::PlaneAccumulator acc;
  for (const Eigen::Vector3d& p : pts) {
    if (std::abs(pl.normal.dot(p) + pl.offset_m) <= gate) acc.add(p);
  }
  if (acc.n < 10 || !acc.fit(pl)) return false;
  const auto& k = c.intrinsics;
  const Eigen::Vector3d ray((u - k.cx_px) / k.fx_px, (v - k.cy_px) / k.fy_px, 1.0);
  const double den = pl.normal.dot(ray);
  if (std::abs(den) < 1e-9) return false;
  out = (-pl.offset_m / den) * ray;
  return true;
}

double peakRssMb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss / 1024.0;
}

}  // namespace

std::string TrialSpec::validate() const {
  std::ostringstream s;
  const std::string l = line.validate(), c = controller.validate();
  if (!l.empty()) s << l << "; ";
  if (!c.empty()) s << c << "; ";
  if (billets < 1) s << "billets must be >= 1; ";
  if (!(gap_m >= 0.05)) s << "gap_m must be >= 0.05 (the photo-eyes need a gap between billets); ";
  const double pitch = line.twin.line.roller_pitch_m;
  if (!(billet.length_m >= 3.0 * pitch)) {
    s << "billet.length_m " << billet.length_m << " is shorter than three roller pitches (" << 3.0 * pitch
      << " m): it would tip between the rollers; ";
  }
  // The twin's own limits on the billet (its bow, twist, width against the groove): refused here,
  // before the calibration or any trial makes a billet, with the scenario's origin.
  const std::string g = sim::validateBillet(billet, line.twin.line);
  if (!g.empty()) s << "the twin cannot build this billet (" << g << "); ";
  if (flaws.empty() && random_flaws < 0) s << "flaws.count must be >= 0; ";
  if (!(flaw_min_length_m > 0.0 && flaw_max_length_m >= flaw_min_length_m)) s << "flaws.length range invalid; ";
  if (!(flaw_max_length_m < billet.length_m - 0.2)) s << "flaws.max_length_m must fit on the billet; ";
  if (!(flaw_head_margin_m >= 0.0 && flaw_tail_margin_m >= 0.0 &&
        flaw_head_margin_m + flaw_tail_margin_m + flaw_max_length_m <= billet.length_m))
    s << "flaws.head_margin and tail_margin must be >= 0 and leave the longest flaw room on the billet; ";
  else if (flaws_at_ends && random_flaws >= 2 &&
           flaw_head_margin_m + flaw_tail_margin_m + 2.0 * flaw_max_length_m + kFlawClearanceM > billet.length_m)
    s << "flaws.at_ends: a flaw at each end, each up to flaws.max_length long and " << kFlawClearanceM
      << " m apart, does not fit between the margins on the billet; ";
  if (!(flaw_min_width_m > 0.0 && flaw_max_width_m >= flaw_min_width_m)) s << "flaws.width range invalid; ";
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

namespace {
/// The calibration dots lie along the billet over this span, centred 1 m behind its head plus the
/// placement's offset (the manipulator's workspace is +-0.4 m along).
constexpr double kDotSpanM = 0.42;

/// A calibration billet with its head at about head_y_m, brought there as calibrateInTwin says.
int placeCalibrationBillet(sim::Twin& twin, const sim::BilletGeometry& g, double head_y_m, double speed_m_s,
                           double approach_m) {
  if (!(approach_m > 0.0) || !(speed_m_s > 0.0)) {
    const int id = twin.addBillet(g, {}, head_y_m);
    twin.stepFor(0.5);
    return id;
  }
  twin.setRollerSurfaceSpeed(speed_m_s);
  const int id = twin.addBillet(g, {}, head_y_m - approach_m);
  const double t_max = twin.timeS() + 3.0 * approach_m / speed_m_s + 1.0;
  while (twin.billetPose(id).translation().y() < head_y_m && twin.timeS() < t_max) twin.step();
  twin.setRollerSurfaceSpeed(0.0);
  twin.stepFor(1.0);
  return id;
}
}  // namespace

std::string CalibrationProcedure::validate() const {
  std::ostringstream s;
  if (points < 4) s << "calibration.points must be >= 4; ";
  if (!(picking_error_m >= 0.0)) s << "calibration.picking_error_mm must be >= 0; ";
  if (!(static_picking_error_m >= 0.0)) s << "calibration.static_picking_error_mm must be >= 0; ";
  if (placements < 1) s << "calibration.placements must be >= 1; ";
  if (!(placement_spacing_m >= 0.0)) s << "calibration.placement_spacing_m must be >= 0; ";
  if (!(approach_m >= 0.0)) s << "calibration.approach_m must be >= 0; ";
  if (!(approach_speed_m_s > 0.0)) s << "calibration.approach_speed_m_s must be > 0; ";
  if (dot_min_increase < 1 || dot_min_increase > 255) s << "calibration.dot_min_increase must be 1..255; ";
  if (dot_window_half_px < 2) s << "calibration.dot_window_half_px must be >= 2; ";
  if (!(dot_depth_gate_m > 0.0)) s << "calibration.dot_depth_gate_mm must be > 0; ";
  if (!(dot_residual_gate_m > 0.0)) s << "calibration.dot_residual_gate_mm must be > 0; ";
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

CalibrationOutcome calibrateInTwin(const hal::SimLineConfig& line, double chalk_offset_m, std::uint64_t seed,
                                   const CalibrationProcedure& proc) {
  CalibrationOutcome out;
  if (const std::string e = proc.validate(); !e.empty()) {
    out.error = "calibration: " + e;
    return out;
  }
  hal::SimLineConfig rest = line;
  rest.twin.line.roller_surface_speed_m_s = 0.0;  // the billet rests for the procedure
  rest.twin.travel_m = 0.0;
  // The line is stopped for the procedure, and with it the cleaning section's brushes and jets.
  rest.twin.perturbations.push_force_sigma_n.setZero();
  rest.twin.perturbations.push_torque_sigma_nm.setZero();
  rest.camera3d.noise_enabled = line.camera3d.noise_enabled;
  sim::BilletGeometry g;
  const double chalk_y = rest.twin.line.chalk_y_m;
  const Eigen::Isometry3d T_wm = rest.twin.manipulator.T_world_M;  // aims the dots only
  const Eigen::Vector3d axis = rest.twin.manipulator.tool_axis_in_m.normalized();
  const double pen_time = rest.twin.manipulator.pen_time_s;
  // Carried at the line's speed, but no faster than a creep: a billet run into place at 2 m/s
  // slides most of a metre once the rollers stop.
  const double speed = std::min(line.twin.line.roller_surface_speed_m_s, proc.approach_speed_m_s);
  // The last placement must still hold the billet on the rollers with its dots on it.
  const double last_offset = proc.placement_spacing_m * (proc.placements - 1);
  if (chalk_y + 1.0 + last_offset > rest.twin.line.last_roller_y_m) {
    out.error = "calibration: calibration.placements x calibration.placement_spacing_m (" +
                std::to_string(last_offset) + " m) puts the calibration billet's head past the last roller";
    return out;
  }
  if (1.0 + last_offset + 0.5 * kDotSpanM > g.length_m - 0.3) {
    out.error = "calibration: calibration.placements x calibration.placement_spacing_m (" +
                std::to_string(last_offset) + " m) puts the dots off the " + std::to_string(g.length_m) +
                " m calibration billet";
    return out;
  }
  struct Dot {
    sim::BilletFace face;
    double across_m, along_m;
    Eigen::Vector3d p_manip;
    sim::ChalkStroke stroke;
  };
  std::vector<Dot> first_dots;  // the first placement's, for the static 2D calibration
  // A calibration billet thrown off the table or fallen through it fails the calibration by name.
  auto leftTable = [&out](const sim::Twin& t) {
    if (t.physicsFault().empty()) return false;
    out.error = "calibration: " + t.physicsFault();
    return true;
  };
  std::vector<pipeline::PointPair> pairs;
  std::mt19937_64 rng(seed ^ 0xCA11u);
  std::normal_distribution<double> pick(0.0, proc.picking_error_m);
  int made = 0;
  std::string last_miss;  // why the last dot that could not be made was not, for the error
  for (int k = 0; k < proc.placements; ++k) {
    // The billet's head 1 m past the chalk, and further downstream at each placement; the dots
    // stay under the chalk, so they sit further back on the billet (CalibrationProcedure).
    const double offset = proc.placement_spacing_m * k;
    const double head_mark = chalk_y + 1.0 + offset;

    // 1. Dots on the resting billet under the chalk, the robot's contact positions in M.
    hal::SimLine mark(rest, seed);
    sim::Twin& tm = mark.twin();
    const int b = placeCalibrationBillet(tm, g, head_mark, speed, proc.approach_m);
    if (leftTable(tm)) return out;
    std::vector<Dot> dots;
    for (int i = 0; i < proc.points; ++i) {
      Dot d;
      d.face = i % 2 ? sim::BilletFace::kB : sim::BilletFace::kA;
      d.across_m = 0.025 + 0.045 * ((i / 2) % 3);
      // Along the billet over the same span whatever their number.
      d.along_m = 1.0 + offset +
                  (proc.points > 1 ? kDotSpanM * (static_cast<double>(i) / (proc.points - 1) - 0.5) : 0.0);
      const Eigen::Vector3d p_b = sim::deformBilletPoint(g, sim::facePointStraight(g, d.face, d.across_m, d.along_m));
      const Eigen::Vector3d aim_m = T_wm.inverse() * tm.billetPointWorld(b, p_b);
      if (const std::string why = tm.moveTo(aim_m + 0.004 * axis, 0.3); !why.empty()) {
        tm.clearFault();  // a dot out of reach is skipped; the next may be made
        last_miss = "dot " + std::to_string(i + 1) + ": " + why;
        continue;
      }
      waitIdle(tm, 10.0);
      tm.penDown(-1);
      tm.stepFor(pen_time + 0.2);
      const sim::ManipulatorState st = tm.manipulatorState();
      const bool touching = st.chalk.touching;
      const Eigen::Vector3d contact_w = st.chalk.point_world;
      tm.penUp();
      tm.stepFor(pen_time + 0.1);
      if (!touching || tm.chalkStrokes().empty()) {
        last_miss = "dot " + std::to_string(i + 1) + ": the chalk did not touch the billet";
        continue;
      }
      d.p_manip = T_wm.inverse() * contact_w;  // what the robot reports of its own tool tip
      d.stroke = tm.chalkStrokes().back().stroke;
      if (d.stroke.points.empty()) continue;
      dots.push_back(d);
    }
    made += static_cast<int>(dots.size());

    // 2. The billet moved back by the chalk offset, under the 3D camera; each dot found as what
    //    became brighter when it was drawn, its 3D point from the depth around it.
    hal::SimLine cap(rest, seed);
    const int bc = placeCalibrationBillet(cap.twin(), g, head_mark - chalk_offset_m, speed, proc.approach_m);
    if (leftTable(cap.twin())) return out;
    render::DepthCapture prev = cap.capture3d(seed);
    for (const Dot& d : dots) {
      cap.addChalk(bc, d.stroke);
      render::DepthCapture now = cap.capture3d(seed);
      double u = 0, v = 0;
      Eigen::Vector3d q;
      if (newBrightBlob(prev.intensity, now.intensity, now.intrinsics.width, proc.dot_min_increase, u, v) &&
          pointFromDepth(now, u, v, proc, q)) {
        if (proc.picking_error_m > 0) q += Eigen::Vector3d(pick(rng), pick(rng), pick(rng));
        pairs.push_back({static_cast<int>(pairs.size() + 1), d.p_manip, q});
      }
      prev = std::move(now);
    }
    if (k == 0) first_dots = std::move(dots);
  }
  if (made < 4) {
    out.error = "calibration: only " + std::to_string(made) + " chalk dots could be made (at least 4 needed" +
                (last_miss.empty() ? std::string(")") : "; the last one missed, " + last_miss + ")");
    return out;
  }
  const pipeline::CalibrationResult cr = pipeline::calibrate(pairs, {}, true);
  out.pairs = pairs;
  const pipeline::RigidFit& fit = cr.without_outliers ? *cr.without_outliers : cr.all_pairs;
  if (!fit.ok()) {
    out.error = "calibration: " + fit.message + " (" + std::to_string(made) + " chalk dots made, " +
                std::to_string(pairs.size()) +
                " found in the 3D camera's intensity and depth: calibration.dot_min_increase, dot_depth_gate_mm and "
                "dot_residual_gate_mm set what counts)";
    return out;
  }
  out.cam3d_to_manip = fit.T_manip_cam3d;
  out.rms_mm = fit.rms_m * 1e3;
  out.points = static_cast<int>(pairs.size());
  out.placements = proc.placements;
  out.flagged = static_cast<int>(cr.outliers.size());
  // Audit against the twin's geometry (never used by a run): T_M_C3 true, for the chalk offset.
  Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
  shift.translation() = Eigen::Vector3d(0, chalk_offset_m, 0);
  const Eigen::Isometry3d T_true = T_wm.inverse() * shift * rest.camera3d.T_world_camera;
  out.angle_to_truth_deg = pipeline::rotationAngleBetween(T_true.linear(), fit.T_manip_cam3d.R) * kRadToDeg;
  out.translation_to_truth_mm = (T_true.translation() - fit.T_manip_cam3d.t).norm() * 1e3;

  // 3. Mode none's static calibration: the dots seen by each face's MT camera with the billet at
  //    rest at the detection station; x_2d -> M by a least-squares line per face. A person reading
  //    the marks off the image by hand adds static_picking_error_m to each x_2d (its own stream:
  //    the rest of the calibration stays as it is).
  std::mt19937_64 static_rng(seed ^ 0x57A71Cu);
  std::normal_distribution<double> static_pick(0.0, proc.static_picking_error_m > 0 ? proc.static_picking_error_m : 1.0);
  for (sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
    const render::MtCameraConfig& mc = face == sim::BilletFace::kA ? rest.camera_a : rest.camera_b;
    const hal::MtCameraGeometry geo = hal::mtCameraGeometry(mc, face, rest.layout);
    std::vector<std::pair<double, Eigen::Vector3d>> obs;  // (x2d m, p_M)
    int on_face = 0;
    for (const Dot& d : first_dots) {
      if (d.face != face) continue;
      ++on_face;
      hal::SimLine det(rest, seed);
      const int bd = det.twin().addBillet(g, {}, geo.row0_y_m + d.along_m - 0.05);
      det.twin().stepFor(0.3);
      if (leftTable(det.twin())) return out;
      const render::MtImage before = det.capture2d(face, seed);
      det.addChalk(bd, d.stroke);
      const render::MtImage after = det.capture2d(face, seed);
      if (!before.error.empty() || !after.error.empty() || before.mono8.empty()) continue;
      double u = 0, v = 0;
      if (!newBrightBlob(before.mono8, after.mono8, after.width, proc.dot_min_increase, u, v)) continue;
      double x2d = (geo.flip_columns ? geo.x_origin_px - u : u - geo.x_origin_px) * geo.mm_per_px * 1e-3;
      if (proc.static_picking_error_m > 0) x2d += static_pick(static_rng);
      obs.emplace_back(x2d, d.p_manip);
    }
    line::StaticFaceCalibration& sc = face == sim::BilletFace::kA ? out.static_a : out.static_b;
    if (obs.size() < 2) {
      out.error = std::string("static 2D calibration of face ") + sim::toString(face) + ": only " +
                  std::to_string(obs.size()) + " of its " + std::to_string(on_face) +
                  " chalk dots found in its MT camera's frame (2 needed; " +
                  "calibration.dot_min_increase sets what brightening counts as a dot)";
      return out;
    }
    std::vector<double> xs;
    std::vector<Eigen::Vector3d> ps;
    for (auto& [x, p] : obs) {
      xs.push_back(x);
      // The dots lie along the resting billet; the chalk meets every flaw on its plane.
      ps.push_back(pipeline::ontoChalkPlane(fit.T_manip_cam3d, p));
      const pipeline::Face pf = face == sim::BilletFace::kA ? pipeline::Face::kA : pipeline::Face::kB;
      out.mt_pairs.push_back({static_cast<int>(out.mt_pairs.size()) + 1, pf, x, p});
    }
    const pipeline::StaticLineFit line_fit = pipeline::fitStaticLine(xs, ps);
    if (!line_fit.ok()) {
      out.error = std::string("static 2D calibration of face ") + sim::toString(face) + ": " + line_fit.message;
      return out;
    }
    sc.direction = line_fit.direction;
    sc.origin_m = line_fit.origin_m;
    (face == sim::BilletFace::kA ? out.static_rms_a_mm : out.static_rms_b_mm) = line_fit.rms_m * 1e3;
  }
  return out;
}

namespace {

/// FlawResult::budget for flaw `t` on billet `b`: see DeviationBudget.
std::optional<DeviationBudget> deviationBudget(const hal::SimLine& simline, const TrialSpec& spec,
                                               const line::ControllerConfig& cc, int b, const sim::FlawLine& t,
                                               const line::FlawRecord& r, const line::FlawDeviation& dev) {
  if (!r.p_cam || r.targets_m.size() != 1 || r.outcome != line::Outcome::kMarked || !std::isfinite(dev.mean_dev_m))
    return std::nullopt;
  const auto pose_capture = simline.billetPoseAt(b, r.t_exposure_s);
  if (!pose_capture) return std::nullopt;
  const sim::BilletGeometry& g = spec.billet;
  const Eigen::Isometry3d& T_wc = spec.line.camera3d.T_world_camera;
  const Eigen::Isometry3d& T_wm = spec.line.twin.manipulator.T_world_M;
  const Eigen::Vector3d axis_w = (T_wm.linear() * spec.line.twin.manipulator.tool_axis_in_m).normalized();
  // The face at `along` behind the head on the actual (bent, twisted) billet, in B: its point
  // at across 0, unit across direction and outward normal.
  struct FaceFrame {
    Eigen::Vector3d p0, u, n;
  };
  auto faceAt = [&](double along) {
    const double h = 1e-3;
    auto point = [&](double across, double a) {
      return sim::deformBilletPoint(g, sim::facePointStraight(g, t.face, across, a));
    };
    FaceFrame f;
    f.p0 = point(0.0, along);
    f.u = (point(h, along) - f.p0).normalized();
    f.n = f.u.cross(point(0.0, along + h) - f.p0).normalized();
    if (f.n.dot(sim::faceNormalStraight(t.face)) < 0.0) f.n = -f.n;
    return f;
  };
  // Across-face coordinate where the tool's axis through target_w meets the face at `along` of
  // the billet at pose T.
  auto landing = [&](const Eigen::Isometry3d& T, const Eigen::Vector3d& target_w, double along) {
    const FaceFrame f = faceAt(along);
    const Eigen::Vector3d n = T.linear() * f.n;
    const double den = n.dot(axis_w);
    if (std::abs(den) < 1e-6) return std::numeric_limits<double>::quiet_NaN();
    const Eigen::Vector3d x = target_w + axis_w * (n.dot(T * f.p0 - target_w) / den);
    return (T.inverse() * x - f.p0).dot(f.u);
  };
  Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
  shift.translation() = Eigen::Vector3d(0, cc.chalk_offset_m, 0);
  const Eigen::Isometry3d at_chalk_ideal = shift * *pose_capture;
  const Eigen::Vector3d p_cam_w = T_wc * *r.p_cam;
  const Eigen::Vector3d calibrated_w = T_wm * cc.cam3d_to_manip.apply(*r.p_cam);
  const Eigen::Vector3d commanded_w = T_wm * r.targets_m.front();
  // The billet as each point along the flaw passes under the chalk: when that point has
  // travelled the chalk offset plus its distance behind the start since the capture.
  const double speed = std::max(1e-3, spec.line.twin.line.roller_surface_speed_m_s);
  const Eigen::Vector3d start_b = sim::deformBilletPoint(g, sim::facePointStraight(g, t.face, t.across_m, t.start_m));
  const double y0 = (*pose_capture * start_b).y();
  const int n_samples = 8;
  // The target in effect as a point passes under the chalk: the last one sent before (a
  // tracking refresh moves it during the stroke), and the refresh frame it came from.
  auto commandedAt = [&](double ts) -> const line::FlawRecord::CommandedTarget* {
    const line::FlawRecord::CommandedTarget* in = nullptr;
    for (const auto& c : r.commanded)
      if (c.t_s <= ts || !in) in = &c;
    return in;
  };
  double transported = 0.0, refreshed = 0.0, at_frames = 0.0;
  bool any_frame = false;
  int used = 0;
  double ts = r.t_exposure_s;
  const double dt = spec.line.truth_history_every_s;
  for (int k = 0; k < n_samples; ++k) {
    const double along = t.length_m * (k + 0.5) / n_samples;
    const Eigen::Vector3d q_b = sim::deformBilletPoint(g, sim::facePointStraight(g, t.face, t.across_m, t.start_m + along));
    const double y_goal = y0 + cc.chalk_offset_m;  // where the chalk stands, along Y
    std::optional<Eigen::Isometry3d> pose;
    const double t_max = r.t_exposure_s + 4.0 * (cc.chalk_offset_m + t.length_m) / speed;
    for (; ts < t_max; ts += dt) {
      pose = simline.billetPoseAt(b, ts);
      if (!pose) break;
      if ((*pose * q_b).y() >= y_goal) break;
    }
    if (!pose || ts >= t_max) break;
    const line::FlawRecord::CommandedTarget* c = commandedAt(ts);
    const Eigen::Vector3d cmd_w = c ? Eigen::Vector3d(T_wm * c->target_m) : commanded_w;
    const double s_transported = landing(*pose, calibrated_w, t.start_m + along);
    transported += s_transported;
    refreshed += landing(*pose, cmd_w, t.start_m + along);
    // With a refresh: this point carried on to the chalk from the billet's pose at the frame
    // the target came from, which the refresh could see.
    std::optional<Eigen::Isometry3d> pose_frame;
    if (c && c->frame_s) pose_frame = simline.billetPoseAt(b, *c->frame_s);
    if (pose_frame) {
      Eigen::Isometry3d on = Eigen::Isometry3d::Identity();
      on.translation() = Eigen::Vector3d(0, y_goal - (*pose_frame * q_b).y(), 0);
      at_frames += landing(on * *pose_frame, calibrated_w, t.start_m + along);
      any_frame = true;
    } else {
      at_frames += s_transported;
    }
    ++used;
  }
  if (used < n_samples) return std::nullopt;
  transported /= used;
  refreshed /= used;
  at_frames /= used;
  const double s_reloc = landing(at_chalk_ideal, p_cam_w + shift.translation(), t.start_m);
  const double s_cal = landing(at_chalk_ideal, calibrated_w, t.start_m);
  DeviationBudget d;
  d.relocalization_mm = (s_reloc - t.across_m) * 1e3;
  d.calibration_mm = (s_cal - s_reloc) * 1e3;
  d.transport_mm = (transported - s_cal) * 1e3;
  d.refresh_mm = (refreshed - transported) * 1e3;
  // With a refresh: the transport until its frame, which the refresh can see, and the motion
  // after it, which it cannot.
  if (any_frame) {
    d.transport_mm = (at_frames - s_cal) * 1e3;
    d.after_refresh_mm = (transported - at_frames) * 1e3;
  }
  d.chalk_mm = (dev.mean_dev_m - (refreshed - t.across_m)) * 1e3;
  const Eigen::Vector3d ridge_w = *pose_capture * Eigen::Vector3d(0, -t.start_m, 0);
  d.capture_lateral_mm = ridge_w.x() * 1e3;
  d.capture_height_mm = (ridge_w.z() - spec.line.layout.ridgeZ()) * 1e3;
  // The roll of the flaw's own section (on a twisted billet the sections lie turned against the
  // head's): its face's normal about +Y against the face's nominal normal.
  const Eigen::Vector3d n_w = pose_capture->linear() * faceAt(t.start_m).n;
  const Eigen::Vector3d n_0 = sim::faceNormalStraight(t.face);
  d.capture_roll_deg = (std::atan2(n_w.x(), n_w.z()) - std::atan2(n_0.x(), n_0.z())) * 180.0 / 3.14159265358979323846;
  for (double v : {d.relocalization_mm, d.calibration_mm, d.transport_mm, d.refresh_mm, d.after_refresh_mm, d.chalk_mm})
    if (!std::isfinite(v)) return std::nullopt;
  return d;
}

/// The candidate lines the detector rejected at a true flaw's place: same billet and face,
/// within kMatchAcrossMm across and within kMatchAlongMm of its extent along. The longest goes
/// into fr.rejected_as.
void rejectedAt(const std::vector<line::RejectedCandidate>& rejected, int billet, const sim::FlawLine& t,
                FlawResult& fr) {
  const double across = t.across_m * 1e3, start = t.start_m * 1e3, end = (t.start_m + t.length_m) * 1e3;
  for (const line::RejectedCandidate& c : rejected) {
    if (c.billet != billet || static_cast<int>(c.face) != static_cast<int>(t.face)) continue;
    const pipeline::RejectedLine& l = c.line;
    if (std::abs(l.x2d_mm - across) > kMatchAcrossMm) continue;
    if (l.start_mm > end + kMatchAlongMm || l.start_mm + l.length_mm < start - kMatchAlongMm) continue;
    ++fr.rejected_pieces;
    if (!fr.rejected_as || l.length_mm > fr.rejected_as->length_mm) fr.rejected_as = l;
  }
}

}  // namespace

line::ControllerConfig trialControllerConfig(const TrialSpec& spec, const CalibrationOutcome& cal) {
  line::ControllerConfig cc = spec.controller;
  cc.cam3d_to_manip = cal.cam3d_to_manip;
  cc.static_a = cal.static_a;
  cc.static_b = cal.static_b;
  cc.static_calibrated = cal.static_calibrated;
  for (auto [face, cam] : {std::pair{sim::BilletFace::kA, &cc.camera_a}, std::pair{sim::BilletFace::kB, &cc.camera_b}}) {
    const render::MtCameraConfig& mc = face == sim::BilletFace::kA ? spec.line.camera_a : spec.line.camera_b;
    const hal::MtCameraGeometry geo = hal::mtCameraGeometry(mc, face, spec.line.layout);
    cam->width_px = mc.intrinsics.width;
    cam->height_px = mc.intrinsics.height;
    cam->mm_per_px = cam->mm_per_px_along = geo.mm_per_px;
    cam->x_origin_px = geo.x_origin_px;
    cam->flip_columns = geo.flip_columns;
    cam->face_min_x2d_mm = 0.0;
    cam->face_max_x2d_mm = spec.billet.width_m * 1e3;
    cam->saturation_level = mc.format == render::PixelFormat::kMono8 ? 0 : (1 << mc.bit_depth) - 1;
  }
  return cc;
}

hal::SimLineConfig trialLineConfig(const TrialSpec& spec) {
  // Rollers for the whole train of billets, from behind the last tail to past the chalk by one
  // billet (a billet that runs off the last roller falls).
  hal::SimLineConfig line = spec.line;
  const double train = spec.billets * (spec.billet.length_m + spec.gap_m);
  line.twin.line.first_roller_y_m = std::min(line.twin.line.first_roller_y_m, spec.head_start_y_m - train - 2.0);
  line.twin.line.last_roller_y_m =
      std::max(line.twin.line.last_roller_y_m, line.twin.line.chalk_y_m + train + spec.billet.length_m);
  line.layout.first_roller_y_m = line.twin.line.first_roller_y_m;
  line.layout.last_roller_y_m = line.twin.line.last_roller_y_m;
  return line;
}

std::vector<std::vector<sim::FlawLine>> trialFlaws(const TrialSpec& spec, std::uint64_t seed,
                                                   std::vector<std::string>& alarms) {
  std::mt19937_64 rng(seed * 2654435761u + 17);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const sim::BilletGeometry& g = spec.billet;
  std::vector<std::vector<sim::FlawLine>> per_billet(static_cast<size_t>(spec.billets));
  int next_id = 1;
  for (int b = 0; b < spec.billets; ++b) {
    auto& fl = per_billet[static_cast<size_t>(b)];
    if (!spec.flaws.empty()) {
      fl = spec.flaws;
      for (auto& f : fl) f.id = next_id++;
      continue;
    }
    int attempts = 0, placed = 0;  // placed: flaws drawn (in pairs, each without its partner)
    while (static_cast<int>(fl.size()) < spec.random_flaws && attempts++ < 1000) {
      sim::FlawLine f;
      f.id = next_id;
      f.face = spec.face_mode == 1 ? sim::BilletFace::kA
               : spec.face_mode == 2 ? sim::BilletFace::kB
               : (u01(rng) < 0.5 ? sim::BilletFace::kA : sim::BilletFace::kB);
      f.length_m = spec.flaw_min_length_m + u01(rng) * (spec.flaw_max_length_m - spec.flaw_min_length_m);
      const double first = spec.flaw_head_margin_m, last = g.length_m - spec.flaw_tail_margin_m - f.length_m;
      f.start_m = first + u01(rng) * (last - first);
      if (spec.flaws_at_ends && placed < 2) f.start_m = placed == 0 ? first : last;
      f.across_m = 0.015 + u01(rng) * (g.width_m - 0.030);
      f.width_m = spec.flaw_min_width_m + u01(rng) * (spec.flaw_max_width_m - spec.flaw_min_width_m);
      f.contrast = spec.flaw_min_contrast + u01(rng) * (spec.flaw_max_contrast - spec.flaw_min_contrast);
      bool clash = false;
      for (const auto& o : fl) {
        if (f.start_m < o.start_m + o.length_m + kFlawClearanceM && o.start_m < f.start_m + f.length_m + kFlawClearanceM)
          clash = true;
      }
      if (clash) continue;
      fl.push_back(f);
      ++next_id;
      ++placed;
      if (spec.face_mode == 3 && static_cast<int>(fl.size()) < spec.random_flaws) {
        // Its twin on the other face, starting within 20 mm of it.
        sim::FlawLine g2 = f;
        g2.id = next_id++;
        g2.face = f.face == sim::BilletFace::kA ? sim::BilletFace::kB : sim::BilletFace::kA;
        g2.start_m = f.start_m + (u01(rng) * 2 - 1) * 0.02;
        if (spec.flaws_at_ends) g2.start_m = std::clamp(g2.start_m, first, last);
        g2.start_m = std::clamp(g2.start_m, 0.0, g.length_m - g2.length_m);  // margins under 20 mm
        g2.across_m = 0.015 + u01(rng) * (g.width_m - 0.030);
        fl.push_back(g2);
      }
    }
    if (static_cast<int>(fl.size()) < spec.random_flaws) {
      std::ostringstream a;
      a << "billet " << b << ": only " << fl.size() << " of the " << spec.random_flaws << " random flaws asked for fit on it, "
        << kFlawClearanceM << " m apart between the margins (flaws.per_billet, flaws.max_length_mm)";
      alarms.push_back(a.str());
    }
  }
  return per_billet;
}

TrialResult runTrial(const TrialSpec& spec, const CalibrationOutcome& cal, std::uint64_t seed) {
  TrialResult res;
  const auto wall0 = std::chrono::steady_clock::now();
  const std::string err = spec.validate();
  if (!err.empty()) {
    res.error = err;
    return res;
  }
  if (!cal.error.empty()) {
    res.error = cal.error;
    return res;
  }
  hal::SimLine simline(trialLineConfig(spec), seed);
  sim::Twin& twin = simline.twin();
  const std::vector<std::vector<sim::FlawLine>> per_billet = trialFlaws(spec, seed, res.alarms);
  const sim::BilletGeometry& g = spec.billet;
  // The train comes onto the line one billet at a time: each where the first starts, gap_m
  // behind the one before (admit(), below); and each leaves the physics once its tail is
  // kRetirePastChalkM past the chalk (retire()). A billet waiting upstream or gone downstream
  // would cost the physics as much as one under the stations: a train of 20 took 6 min.
  std::vector<double> head0(static_cast<size_t>(spec.billets), 0.0);  // each head's Y when added
  head0[0] = spec.head_start_y_m;
  twin.addBillet(g, per_billet[0], head0[0]);
  const line::ControllerConfig cc = trialControllerConfig(spec, cal);
  // The devices by the site's choice of backend (the twin's own unless it says otherwise).
  hal::AssembledDevices devices;
  const std::string dev_err = hal::builtinRegistry().assemble(spec.site, &simline, devices);
  if (!dev_err.empty()) {
    res.error = dev_err;
    return res;
  }
  std::unique_ptr<hal::SessionRecorder> recorder;
  if (!spec.record_dir.empty()) {
    std::string rec_err;
    recorder = hal::SessionRecorder::create(spec.record_dir, devices, rec_err);
    if (!recorder) {
      res.error = "cannot record the session: " + rec_err;
      return res;
    }
  }
  const hal::AssembledDevices& line_devices = recorder ? recorder->devices() : devices;
  line::LineDevices dev{line_devices.clock, line_devices.camera_a, line_devices.camera_b, line_devices.camera3d,
                        line_devices.e1, line_devices.e2, line_devices.manipulator, line_devices.io};
  line::LineController ctl(cc, dev);
  const double speed = std::max(1e-3, spec.line.twin.line.roller_surface_speed_m_s);
  const double travel = (spec.line.twin.line.chalk_y_m - spec.head_start_y_m) +
                        spec.billets * (g.length_m + spec.gap_m) + 0.5;
  // Until every tail is past the chalk station (a billet slowed by the perturbations takes
  // longer), within twice the nominal time.
  const double chalk_y = spec.line.twin.line.chalk_y_m;
  auto tailY = [&](int b) {
    if (b >= twin.billetCount()) return -std::numeric_limits<double>::infinity();
    return head0[static_cast<size_t>(b)] + twin.billetTravel(b) - g.length_m;
  };
  auto admit = [&] {
    const int b = twin.billetCount();
    if (b >= spec.billets) return;
    const double head = tailY(b - 1) - spec.gap_m;
    if (head < spec.head_start_y_m) return;
    head0[static_cast<size_t>(b)] = head;
    twin.addBillet(g, per_billet[static_cast<size_t>(b)], head);
  };
  // The audit of a billet's flaws against the twin's truth (never read by the controller): each
  // true flaw matched to the controller's record, its chalk strokes on the billet's surface and
  // its deviation budget. Done as the billet leaves the physics, once every one of its flaws has
  // its outcome, and its pose history dropped then: a train's memory does not grow with those
  // of the billets gone by (3.7 MB a billet). What is left is audited at the end.
  const double chalk_w = spec.line.twin.manipulator.chalk_width_m;
  std::vector<char> used;  // ctl.flaws() matched to a true flaw, by index
  std::vector<std::vector<FlawResult>> audited(static_cast<size_t>(spec.billets));
  std::vector<char> audit_done(static_cast<size_t>(spec.billets), 0);
  auto auditBillet = [&](int b) {
    used.resize(ctl.flaws().size(), 0);
    const std::vector<line::RejectedCandidate> rejected = ctl.rejectedCandidates();
    std::vector<FlawResult>& out = audited[static_cast<size_t>(b)];
    for (const sim::FlawLine& t : per_billet[static_cast<size_t>(b)]) {
      FlawResult fr;
      fr.billet = b;
      fr.truth = t;
      // The controller's flaw for this one: same billet and face, x close, extents meeting.
      std::optional<size_t> match;
      const double t_start = t.start_m * 1e3, t_end = (t.start_m + t.length_m) * 1e3;
      for (size_t i = 0; i < ctl.flaws().size(); ++i) {
        const line::FlawRecord& r = ctl.flaws()[i];
        if (used[i] || r.billet != b || static_cast<int>(r.detection.face) != static_cast<int>(t.face)) continue;
        if (std::abs(r.detection.x2d_mm - t.across_m * 1e3) > kMatchAcrossMm) continue;
        const double r_start = r.detection.start_mm, r_end = r_start + r.detection.length_mm;
        if (r_start > t_end + kMatchAlongMm || r_end < t_start - kMatchAlongMm) continue;
        if (std::abs(r_start - t_start) > kMatchAlongMm + kMatchAlongShare * t_start) continue;
        if (!match || std::abs(r_start - t_start) < std::abs(ctl.flaws()[*match].detection.start_mm - t_start))
          match = i;
      }
      if (match) {
        fr.record = ctl.flaws()[*match];
        used[*match] = 1;
      }
      std::vector<line::ChalkSample> chalk;
      if (fr.record && fr.record->t_press_s > 0) {
        for (const auto& st : twin.chalkStrokes()) {
          if (st.billet_id != b && st.billet_id != -1) continue;
          if (st.end_time_s < fr.record->t_press_s - 1e-6 || st.start_time_s > fr.record->t_lift_s + 1e-6) continue;
          fr.chalk_missed_steps += st.missed_steps;
          fr.chalk_bottomed_steps += st.bottomed_out_steps;
          fr.chalk_points += static_cast<int>(st.stroke.points.size());
          for (const auto& p : st.stroke.points) {
            const Eigen::Vector2d sc = render::surfaceCoordOf(g, p);
            line::ChalkSample s;
            if (sc.x() >= 0 && sc.x() <= g.width_m) {
              s.face = sim::BilletFace::kB;
              s.across_m = sc.x();
            } else if (sc.x() > g.width_m && sc.x() <= 2 * g.width_m) {
              s.face = sim::BilletFace::kA;
              s.across_m = sc.x() - g.width_m;
            } else {
              continue;
            }
            s.along_m = sc.y();
            chalk.push_back(s);
          }
        }
      }
      fr.deviation = line::measureDeviation(t, chalk, chalk_w);
      if (fr.record) fr.budget = deviationBudget(simline, spec, cc, b, t, *fr.record, fr.deviation);
      if (!fr.record) {
        fr.outcome = "unmarked";
        fr.reason = "not detected by the 2D cameras";
        rejectedAt(rejected, b, t, fr);
        if (fr.rejected_as) {
          const pipeline::RejectedLine& l = *fr.rejected_as;
          std::ostringstream why;
          why << std::fixed << std::setprecision(1) << ": the line there was rejected as "
              << pipeline::toString(l.reason) << " (" << l.length_mm << " mm long from " << l.start_mm << " mm, "
              << l.width_mm << " mm wide, score " << l.score << ")";
          if (fr.rejected_pieces > 1) why << ", the longest of " << fr.rejected_pieces << " pieces rejected there";
          fr.reason += why.str();
        }
      } else {
        fr.outcome = line::toString(fr.record->outcome);
        fr.reason = fr.record->reason;
      }
      out.push_back(std::move(fr));
    }
    audit_done[static_cast<size_t>(b)] = 1;
  };
  auto settled = [&](int b) {
    for (const line::FlawRecord& r : ctl.flaws())
      if (r.billet == b && r.outcome == line::Outcome::kPending) return false;
    return true;
  };
  auto retire = [&] {
    for (int b = 0; b < twin.billetCount(); ++b) {
      if (twin.billetRetired(b) || tailY(b) < chalk_y + kRetirePastChalkM) continue;
      bool drawing = false;
      for (const auto& st : twin.chalkStrokes()) drawing = drawing || (st.open && st.billet_id == b);
      if (drawing) continue;
      twin.retireBillet(b);
      if (settled(b)) {
        auditBillet(b);
        simline.forgetPoses(b);
      }
    }
  };
  auto line_empty = [&] {
    if (twin.billetCount() < spec.billets) return false;
    for (int b = 0; b < spec.billets; ++b)
      if (tailY(b) < chalk_y + 0.5) return false;
    return true;
  };
  const double t_end = 2.0 * travel / speed + 60.0;
  long done_event = -1;
  double next_progress_s = 0.0;
  const std::string run_err = ctl.run(t_end, [&] {
    if (spec.on_progress) {
      const double now = simline.clock().nowS();
      if (now >= next_progress_s) {
        spec.on_progress(std::min(1.0, now * speed / travel));
        next_progress_s = now + 1.0;
      }
    }
    admit();
    retire();
    const bool empty = line_empty();
    if (empty && recorder && done_event < 0) done_event = recorder->clockEvents();
    return empty;
  });
  if (!run_err.empty()) {
    res.error = run_err;
    return res;
  }
  // A trial whose billet fell through the table or was thrown off it measured nothing: its
  // flaws would read as missed by the 2D cameras.
  if (const std::string& fault = twin.physicsFault(); !fault.empty()) {
    res.error = fault;
    return res;
  }
  if (recorder) {
    const std::string rec_err = recorder->finish();
    if (!rec_err.empty()) {
      res.error = "the session was not recorded whole: " + rec_err;
      return res;
    }
    res.records = ctl.flaws();
    res.record_t_end_s = t_end;
    res.record_done_event = done_event;
  }
  res.sim_time_s = simline.clock().nowS();
  for (int b = 0; b < spec.billets; ++b) {
    if (b >= twin.billetCount()) {
      std::ostringstream a;
      a << "billet " << b << " never came onto the line: billet " << b - 1 << "'s tail is at y = " << tailY(b - 1)
        << " m after " << res.sim_time_s << " s, short of " << spec.head_start_y_m + spec.gap_m
        << " m (stalled on the roller table?)";
      res.alarms.push_back(a.str());
      continue;
    }
    if (tailY(b) < chalk_y + 0.5) {
      std::ostringstream a;
      a << "billet " << b << " did not clear the chalk station: its tail is at y = " << tailY(b) << " m after "
        << res.sim_time_s << " s (stalled on the roller table?)";
      res.alarms.push_back(a.str());
    }
  }
  for (const auto& a : ctl.alarms()) res.alarms.push_back(a);
  for (const auto& p : ctl.frameProblems()) res.alarms.push_back(p);
  res.samples = ctl.samples();

  res.rejected = ctl.rejectedCandidates();
  for (int b = 0; b < spec.billets; ++b) {
    if (!audit_done[static_cast<size_t>(b)]) auditBillet(b);
    for (FlawResult& fr : audited[static_cast<size_t>(b)]) res.flaws.push_back(std::move(fr));
  }
  used.resize(ctl.flaws().size(), 0);
  for (size_t i = 0; i < ctl.flaws().size(); ++i) {
    if (!used[i]) res.false_detections.push_back(ctl.flaws()[i]);
  }
  for (const auto& st : twin.chalkStrokes()) {
    res.strokes.push_back({st.billet_id, st.start_time_s, st.end_time_s, static_cast<int>(st.stroke.points.size()),
                           st.touching_steps, st.missed_steps, st.bottomed_out_steps});
  }
  if (!spec.scene_vtm.empty()) {
    // The scene's meshes come on top of a heap the run has fragmented (2D and 3D frames freed
    // in between): give the free pages back first, or the peak is theirs too.
    malloc_trim(0);
    std::vector<render::VtkCameraMarker> cams;
    cams.push_back({"C3", spec.line.camera3d.T_world_camera, spec.line.camera3d.intrinsics, 0.3});
    cams.push_back({"CA", spec.line.camera_a.T_world_camera, spec.line.camera_a.intrinsics, 0.2});
    cams.push_back({"CB", spec.line.camera_b.T_world_camera, spec.line.camera_b.intrinsics, 0.2});
    const std::string e = render::writeVtkScene(spec.scene_vtm, simline.scene(), {}, cams);
    if (!e.empty()) res.alarms.push_back("VTK scene not written: " + e);
  }
  res.render_s = simline.renderSeconds();
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  res.peak_rss_mb = peakRssMb();
  return res;
}

ReplayResult replayTrial(const TrialSpec& spec, const CalibrationOutcome& cal, const std::string& dir,
                         const RecordedEnd& rec_end) {
  ReplayResult res;
  const auto wall0 = std::chrono::steady_clock::now();
  const std::string err = spec.validate();
  if (!err.empty()) {
    res.error = err;
    return res;
  }
  std::string open_err;
  const std::unique_ptr<hal::SessionReplay> session = hal::SessionReplay::open(dir, open_err);
  if (!session) {
    res.error = open_err;
    return res;
  }
  const hal::AssembledDevices& d = session->devices();
  line::LineDevices dev{d.clock, d.camera_a, d.camera_b, d.camera3d, d.e1, d.e2, d.manipulator, d.io};
  line::LineController ctl(trialControllerConfig(spec, cal), dev);
  // Stopped where the recording was: at its end time, or at the clock event where its harness
  // found the line empty.
  const double end = session->endS();
  const std::string run_err = ctl.run(rec_end.t_end_s, [&] {
    return rec_end.done_event >= 0 && session->clockEvents() >= rec_end.done_event;
  });
  if (!run_err.empty()) {
    res.error = run_err;
    return res;
  }
  res.records = ctl.flaws();
  for (const auto& a : ctl.alarms()) res.alarms.push_back(a);
  for (const auto& p : ctl.frameProblems()) res.alarms.push_back(p);
  res.calls_replayed = session->callsReplayed();
  res.calls_diverged = session->callsDiverged();
  res.divergences = session->divergences();
  res.unreplayed = session->unreplayed();
  res.start_s = session->startS();
  res.end_s = end;
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return res;
}

CalibrationProcedure scenarioCalibration(const scenarios::Scenario& s) {
  CalibrationProcedure p;
  p.points = s.calibration_points;
  p.picking_error_m = s.picking_error_mm * 1e-3;
  p.static_picking_error_m = s.static_picking_error_mm * 1e-3;
  p.placements = s.calibration_placements;
  p.placement_spacing_m = s.calibration_placement_spacing_m;
  p.approach_m = s.calibration_approach_m;
  p.approach_speed_m_s = s.calibration_approach_speed_m_s;
  p.dot_min_increase = s.calibration_dot_min_increase;
  p.dot_window_half_px = s.calibration_dot_window_half_px;
  p.dot_depth_gate_m = s.calibration_dot_depth_gate_mm * 1e-3;
  p.dot_residual_gate_m = s.calibration_dot_residual_gate_mm * 1e-3;
  return p;
}

TrialSpec scenarioTrialSpec(const scenarios::Scenario& s) {
  TrialSpec t;
  t.line.twin.line.roller_surface_speed_m_s = s.speed_m_s;
  auto& p = t.line.twin.perturbations;
  const double k = s.perturbation_scale;  // perturbations.scale
  p.roller_height_sigma_m = k * s.roller_height_sigma_mm * 1e-3;
  p.roller_lateral_sigma_m = k * s.roller_lateral_sigma_mm * 1e-3;
  p.roller_eccentricity_sigma_m = k * s.roller_eccentricity_sigma_mm * 1e-3;
  p.groove_asymmetry_sigma_rad = k * s.groove_asymmetry_sigma_deg * 3.14159265358979323846 / 180.0;
  p.push_force_sigma_n = k * Eigen::Vector3d(s.push_force_sigma_n[0], s.push_force_sigma_n[1], s.push_force_sigma_n[2]);
  p.push_torque_sigma_nm = k * Eigen::Vector3d(s.push_torque_sigma_nm[0], s.push_torque_sigma_nm[1], s.push_torque_sigma_nm[2]);
  if (s.fixed_installation) p.installation_seed = s.seed;
  t.line.twin.max_run_time_s = 1e6;
  t.line.trigger_every_mm = s.trigger_every_mm;
  t.line.trigger_from_head = s.trigger_from_head;
  t.line.e1_at_detection_eye = s.e1_at_detection_eye;
  t.line.latch_eyes = s.latch_eyes;
  t.line.acquisition_s = s.acquisition_ms * 1e-3;
  t.line.camera3d_exposure_delay_s = s.camera3d_exposure_delay_ms * 1e-3;
  t.line.camera3d_stamps_exposure = s.camera3d_stamps_exposure;
  t.line.camera3d_fail_probability = s.camera3d_fail_probability;
  t.line.chalk_sensor = s.chalk_sensor;
  t.line.chalk_sensor_fail_probability = s.chalk_sensor_fail_probability;
  t.line.camera2d_drop_probability = s.camera2d_drop_probability;
  t.line.camera3d.noise_sigma_m = s.depth_noise_mm * 1e-3;
  for (std::size_t n = 0; n < t.line.twin.encoders.size() && n < 2; ++n) {  // E1, E2
    sim::EncoderConfig& e = t.line.twin.encoders[n];
    e.slip_fraction = n == 0 ? s.e1_slip_fraction : s.e2_slip_fraction;
    e.slip_sigma = n == 0 ? s.e1_slip_sigma : s.e2_slip_sigma;
    e.slip_correlation_length_m = s.encoder_slip_correlation_m;
  }
  t.line.camera3d.intensity_gain = s.intensity_gain;
  t.line.camera_a.gain_db = t.line.camera_b.gain_db = s.mt_gain_db;
  t.billet.length_m = s.billet_length_m;
  t.billet.width_m = s.billet_width_mm * 1e-3;
  t.billet.bow_m = s.bow_mm * 1e-3;
  t.billet.twist_rad_per_m = s.twist_deg_per_m * 3.14159265358979323846 / 180.0;
  t.billet.corner_radius_m = s.corner_radius_mm * 1e-3;
  t.billets = s.billets;
  t.gap_m = s.gap_m;
  t.random_flaws = s.flaws_per_billet;
  t.face_mode = s.faces == "A" ? 1 : s.faces == "B" ? 2 : s.faces == "pairs" ? 3 : 0;
  t.flaw_min_length_m = s.flaw_min_length_mm * 1e-3;
  t.flaw_max_length_m = s.flaw_max_length_mm * 1e-3;
  t.flaw_min_width_m = s.flaw_min_width_mm * 1e-3;
  t.flaw_max_width_m = s.flaw_max_width_mm * 1e-3;
  t.flaw_min_contrast = s.flaw_min_contrast;
  t.flaw_max_contrast = s.flaw_max_contrast;
  t.flaw_head_margin_m = s.flaw_head_margin_mm * 1e-3;
  t.flaw_tail_margin_m = s.flaw_tail_margin_mm * 1e-3;
  t.flaws_at_ends = s.flaws_at_ends;
  line::parseRelocMode(s.mode, t.controller.mode);
  t.controller.latency = s.latency == "zero" ? line::LatencyModel::kZero
                         : s.latency == "fixed_ms" ? line::LatencyModel::kFixed
                                                    : line::LatencyModel::kMeasured;
  t.controller.fixed_latency_s = s.fixed_latency_ms * 1e-3;
  t.controller.latency_quantum_s = s.latency_quantum_ms * 1e-3;
  t.controller.pose_refresh = s.pose_refresh;
  t.controller.e1_scale_from_e2 = s.e1_scale_from_e2;
  t.controller.e1_scale_min_travel_m = s.e1_scale_min_travel_m;
  t.controller.e1_scale_max_deviation = s.e1_scale_max_deviation;
  t.controller.chalk_offset_m = s.chalk_offset_m;
  t.line.twin.line.chalk_y_m = t.line.camera3d.T_world_camera.translation().y() + s.chalk_offset_m;
  // The manipulator stands at the chalk station: it moves with line.chalk_offset_m, or every
  // calibration dot and every flaw lies outside its workspace.
  t.line.twin.manipulator.T_world_M.translation().y() += t.line.twin.line.chalk_y_m - sim::LineConfig{}.chalk_y_m;
  {
    // The twin's pen moves its tip linearly over pen_lift_m in pen_time_s, down onto a target
    // press_depth_m inside the surface: the chalk touches after (lift - depth) of the stroke, and
    // after pen up it leaves once the tip has come back out by the depth (the controller scales
    // that by the compression it reads).
    const sim::ManipulatorConfig& mc = t.line.twin.manipulator;
    const double depth = std::clamp(s.press_depth_mm * 1e-3 / mc.pen_lift_m, 0.0, 1.0);
    t.controller.pen_lead_s = s.pen_lead_ms >= 0.0 ? s.pen_lead_ms * 1e-3 : mc.pen_time_s * (1.0 - depth);
    t.controller.lift_lead_s = s.lift_lead_ms >= 0.0 ? s.lift_lead_ms * 1e-3 : mc.pen_time_s * depth;
  }
  t.line.twin.manipulator.chalk_width_m = s.chalk_width_mm * 1e-3;
  t.controller.overdraw_m = s.overdraw_mm * 1e-3;
  t.controller.move_speed_m_s = s.move_speed_m_s;
  t.controller.press_depth_m = s.press_depth_mm * 1e-3;
  t.controller.chalk_contact_min_m = s.chalk_contact_min_mm * 1e-3;
  t.controller.chalk_min_contact_fraction = s.chalk_min_contact_fraction;
  t.controller.max_late_start_m = s.max_late_start_mm * 1e-3;
  t.controller.fallback_margin_m = s.fallback_margin_mm * 1e-3;
  t.controller.tail_frames_grace_s = s.tail_frames_grace_ms * 1e-3;
  t.controller.coverage_tolerance_mm = s.coverage_tolerance_mm;
  t.controller.e1_standstill_s = s.e1_standstill_ms * 1e-3;
  t.controller.stroke_gap_m = s.stroke_gap_mm * 1e-3;
  t.controller.preposition = s.preposition;
  t.controller.acquisition_timeout_s = s.acquisition_timeout_ms * 1e-3;
  t.controller.latch_retry_s = s.latch_retry_s;
  t.controller.busy_capture_max_m = s.busy_camera_max_mm * 1e-3;
  t.controller.line_samples = s.line_frames;
  pipeline::parseProjectionScale(s.projection_scale, t.controller.projection.scale);
  {
    pipeline::DescriptorConfig& d = t.controller.descriptor;
    d.h1 = s.descriptor_h1;
    d.grid = s.descriptor_grid;
    d.harmonic_m = s.descriptor_harmonic_m;
    d.cell_mm = s.descriptor_cell_mm;
    d.smooth_mm = s.descriptor_smooth_mm;
    d.search_half_across_mm = d.search_half_along_mm = s.descriptor_search_half_mm;
    if (s.descriptor_search_half_along_mm > 0.0) d.search_half_along_mm = s.descriptor_search_half_along_mm;
    d.flaw_mask_half_width_mm = s.descriptor_mask_half_width_mm;
    d.refine_grid = s.descriptor_refine_grid;
    d.refine_half_mm = s.descriptor_refine_half_mm;
    t.controller.detection.descriptor = d;  // D_2d and D_3d alike
    t.controller.fusion.h2_m = s.fusion_h2_mm * 1e-3;
    t.controller.fusion.along_from_descriptor = s.fusion_along_from_descriptor;
  }
  t.controller.x2d_perspective = s.x2d_perspective;
  t.controller.mt_standoff_m = t.line.layout.mt_standoff_m;
  t.controller.refresh_lead_s = s.refresh_lead_s;
  t.controller.refresh_min_s = s.refresh_min_s;
  t.controller.refresh_guard_s = s.refresh_guard_s;
  t.controller.refresh_max_shift_m = s.refresh_max_shift_mm * 1e-3;
  t.controller.refresh_crop_half_m = s.refresh_crop_half_mm * 1e-3;
  t.controller.refresh_twist = s.refresh_twist;
  t.controller.refresh_track = s.refresh_track;
  t.controller.refresh_twist_inlier_m = s.refresh_twist_inlier_mm * 1e-3;
  t.controller.refresh_twist_min_points = s.refresh_twist_min_points;
  t.controller.refresh_pixel_step = s.refresh_pixel_step;
  t.controller.refresh_latency_quantum_s = s.refresh_quantum_ms * 1e-3;
  t.controller.tool_axis_m = t.line.twin.manipulator.tool_axis_in_m;
  // Glow along the rounded corners reaches onto the face: the edge margin covers the radius.
  t.controller.detection.setCornerRadius(s.corner_radius_mm);
  t.controller.detection.max_width_mm = s.detection_max_width_mm;
  // x_2d from the face's centre between the corners' glow: the billet's shift across and up at
  // the detection station stays out of it (docs/figures.md, 'Where the deviation comes from').
  t.controller.detection.track_face_edges = s.track_face_edges;
  t.controller.detection.edge_search_mm = s.edge_search_mm;
  t.controller.detection.edge_pair_tolerance_mm = s.edge_pair_tolerance_mm;
  t.controller.detection.edge_step_tolerance_mm = s.edge_step_tolerance_mm;
  t.controller.detection.edge_step_balance = s.edge_step_balance;
  t.controller.detection.edge_peak_ratio = s.edge_peak_ratio;
  t.controller.detection.edge_single_band_near_mm = s.edge_single_band_near_mm;
  t.controller.detection.edge_single_band_far_mm = s.edge_single_band_far_mm;
  t.controller.detection.edge_single_face_ratio = s.edge_single_face_ratio;
  t.controller.projection.outer_edge_inset_m = (2.0 - std::sqrt(2.0)) * s.corner_radius_mm * 1e-3;
  t.controller.projection.face_width_m = s.billet_width_mm * 1e-3;
  t.controller.face_extraction.billet_width_m = s.billet_width_mm * 1e-3;
  t.controller.face_extraction.corner_radius_m = s.corner_radius_mm * 1e-3;
  // The table carries a billet past the chalk, wherever line.chalk_offset_m puts it (trialLineConfig
  // extends it further for a train of billets).
  t.line.twin.line.last_roller_y_m =
      std::max(t.line.twin.line.last_roller_y_m, t.line.twin.line.chalk_y_m + t.billet.length_m + t.line.twin.line.roller_pitch_m);
  t.line.layout.last_roller_y_m = t.line.twin.line.last_roller_y_m;
  return t;
}

}  // namespace billetmark::app
