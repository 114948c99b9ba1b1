#include "pipeline/mt_section.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>

namespace billetmark::pipeline {
namespace {

/// A face's outward normal and x_2d direction in the section's (X, Z) plane.
struct FaceAxes {
  Eigen::Vector2d n, u;
};
FaceAxes axes(Face f) {
  const double r = 1.0 / std::sqrt(2.0);
  return f == Face::kA ? FaceAxes{{r, r}, {r, -r}} : FaceAxes{{-r, r}, {r, r}};
}
const MtFaceView& view(const MtSectionGeometry& g, Face f) { return f == Face::kA ? g.a : g.b; }

/// Camera coordinates (across X along x_2d, depth Z) of the face point `a` mm from the face's
/// centre line, for the section at `pose`: X = X0 + a Xa, Z = Z0 + a Za.
struct Linear {
  double x0, xa, z0, za;
};
Linear cameraLine(const MtSectionGeometry& g, Face f, const MtSectionPose& p) {
  const FaceAxes ax = axes(f);
  const double c = std::cos(p.roll_rad), s = std::sin(p.roll_rad);
  auto rot = [&](const Eigen::Vector2d& v) { return Eigen::Vector2d(c * v.x() + s * v.y(), -s * v.x() + c * v.y()); };
  const Eigen::Vector2d centre = 0.5 * g.width_mm * ax.n;
  const Eigen::Vector2d camera = (0.5 * g.width_mm + g.standoff_mm) * ax.n;
  const Eigen::Vector2d o = Eigen::Vector2d(p.dx_mm, p.dz_mm) + rot(centre) - camera;
  const Eigen::Vector2d du = rot(ax.u);
  return {o.dot(ax.u), du.dot(ax.u), -o.dot(ax.n), -du.dot(ax.n)};
}
double columnOf(const MtSectionGeometry& g, Face f, const MtSectionPose& p, double a_mm) {
  const Linear l = cameraLine(g, f, p);
  const MtFaceView& v = view(g, f);
  const double ratio = (l.x0 + a_mm * l.xa) / (l.z0 + a_mm * l.za);
  return v.axis_px + (v.flip_columns ? -1.0 : 1.0) * ratio * g.standoff_mm / v.mm_per_px;
}

}  // namespace

std::string MtSectionGeometry::validate() const {
  std::ostringstream s;
  if (!(width_mm > 0.0)) s << "width_mm must be > 0; ";
  if (!(glow_inset_mm >= 0.0 && glow_inset_mm < 0.5 * width_mm)) s << "glow_inset_mm must be in [0, width/2); ";
  if (!(standoff_mm > width_mm)) s << "standoff_mm must exceed the face width; ";
  for (const MtFaceView* v : {&a, &b}) {
    if (!(v->mm_per_px > 0.0) || !std::isfinite(v->axis_px)) s << "each camera needs mm_per_px > 0 and a finite axis; ";
  }
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

void mtGlowColumns(const MtSectionGeometry& g, Face face, const MtSectionPose& pose, double& lo_px, double& hi_px) {
  const double e = 0.5 * g.width_mm - g.glow_inset_mm;
  const double c0 = columnOf(g, face, pose, -e), c1 = columnOf(g, face, pose, e);
  lo_px = std::min(c0, c1);
  hi_px = std::max(c0, c1);
}

MtSectionPose solveMtSection(const MtSectionGeometry& g_in, double a_lo_px, double a_hi_px, double b_lo_px,
                             double b_hi_px, double max_rms_px) {
  MtSectionPose p;
  const std::string err = g_in.validate();
  if (!err.empty()) {
    p.message = "section geometry: " + err;
    return p;
  }
  const Eigen::Vector4d obs(a_lo_px, a_hi_px, b_lo_px, b_hi_px);
  if (!obs.allFinite()) {
    p.message = "the corner glow of a face was not found in this frame";
    return p;
  }
  // Unknowns: roll, shift across and up, and how far inside the edges the glow peaks (the same on
  // both faces; it depends on the glow's spread and the corner's radius more than any setting
  // gives). Four columns, four unknowns: the centres' sum and difference give the roll and the
  // shift up, the widths' difference the shift across, their sum the glow's inset.
  MtSectionGeometry g = g_in;
  auto residual = [&](const Eigen::Vector4d& x) {
    MtSectionPose q;
    q.roll_rad = x(0);
    q.dx_mm = x(1);
    q.dz_mm = x(2);
    g.glow_inset_mm = x(3);
    Eigen::Vector4d r;
    mtGlowColumns(g, Face::kA, q, r(0), r(1));
    mtGlowColumns(g, Face::kB, q, r(2), r(3));
    return Eigen::Vector4d(r - obs);
  };
  Eigen::Vector4d x(0.0, 0.0, 0.0, g_in.glow_inset_mm);
  const Eigen::Vector4d h(1e-6, 1e-4, 1e-4, 1e-4);
  bool converged = false;
  for (int it = 0; it < 30 && !converged; ++it) {
    const Eigen::Vector4d r = residual(x);
    Eigen::Matrix4d J;
    for (int k = 0; k < 4; ++k) {
      Eigen::Vector4d xp = x;
      xp(k) += h(k);
      J.col(k) = (residual(xp) - r) / h(k);
    }
    const Eigen::Vector4d step = J.colPivHouseholderQr().solve(-r);
    if (!step.allFinite()) break;
    x += step;
    converged = std::abs(step(0)) < 1e-9 && step.tail<3>().cwiseAbs().maxCoeff() < 1e-6;
  }
  const Eigen::Vector4d r = residual(x);
  p.rms_px = std::sqrt(r.squaredNorm() / 4.0);
  p.glow_inset_mm = x(3);
  if (!converged || !x.allFinite() || std::abs(x(0)) > 0.5) {
    p.message = "the section's pose did not converge";
    return p;
  }
  p.roll_rad = x(0);
  p.dx_mm = x(1);
  p.dz_mm = x(2);
  if (p.rms_px > max_rms_px || !(x(3) >= 0.0 && x(3) < 0.25 * g_in.width_mm)) {
    std::ostringstream s;
    s << "the four glow columns fit no section (RMS " << p.rms_px << " px, glow " << x(3) << " mm inside the edges)";
    p.message = s.str();
    return p;
  }
  p.ok = true;
  return p;
}

double perspectiveX2dCorrection(const MtSectionGeometry& g, Face face, const MtSectionPose& pose, double column_px) {
  const MtFaceView& v = view(g, face);
  const double sign = v.flip_columns ? -1.0 : 1.0;
  const Linear l = cameraLine(g, face, pose);
  const double ratio = sign * (column_px - v.axis_px) * v.mm_per_px / g.standoff_mm;
  const double a = (ratio * l.z0 - l.x0) / (l.xa - ratio * l.za);
  MtSectionGeometry gp = g;
  gp.glow_inset_mm = pose.glow_inset_mm;
  double lo = 0.0, hi = 0.0;
  mtGlowColumns(gp, face, pose, lo, hi);
  const double linear = sign * (column_px - 0.5 * (lo + hi)) * v.mm_per_px;
  return a - linear;
}

}  // namespace billetmark::pipeline
