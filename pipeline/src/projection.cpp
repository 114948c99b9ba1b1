#include "pipeline/projection.hpp"

#include <cmath>
#include <limits>
#include <sstream>

namespace billetmark::pipeline {

namespace {
/// Whether x_2d counts from the face's outer corner (not the ridge): on face A the ridge is
/// x_max, on face B it is x_min.
bool outerIsReference(Face which, const ProjectionConfig& config) {
  const bool xmax = config.edge(which) == ReferenceEdge::kXMax;
  return which == Face::kA ? !xmax : xmax;
}
}  // namespace

const char* toString(ReferenceEdge e) { return e == ReferenceEdge::kXMax ? "x_max" : "x_min"; }

const char* toString(ProjectionScale s) { return s == ProjectionScale::kMeasured ? "measured" : "nominal"; }

bool parseProjectionScale(const std::string& s, ProjectionScale& out) {
  if (s == "measured") out = ProjectionScale::kMeasured;
  else if (s == "nominal") out = ProjectionScale::kNominal;
  else return false;
  return true;
}

namespace {
/// kNominal: the ridge of `face` at y_3d = 0 and the unit direction across the face away from
/// it (the ridge is x_max on face A, x_min on face B). False when the edges coincide.
bool ridgeAndOutward(const FaceFit& face, Face which, Eigen::Vector3d& ridge, Eigen::Vector3d& outward) {
  ridge = which == Face::kA ? face.edge_max_at_y0 : face.edge_min_at_y0;
  const Eigen::Vector3d outer = which == Face::kA ? face.edge_min_at_y0 : face.edge_max_at_y0;
  outward = outer - ridge;
  const double n = outward.norm();
  if (!(n > 1e-9) || !std::isfinite(n)) return false;
  outward /= n;
  return true;
}
}  // namespace

std::string ProjectionConfig::validate() const {
  if (!(face_width_m > 0.0) || !std::isfinite(face_width_m)) return "face_width_m must be > 0";
  if (!(outer_edge_inset_m >= 0.0) || !(outer_edge_inset_m < 0.25 * face_width_m)) {
    return "outer_edge_inset_m must be in [0, face_width_m / 4)";
  }
  if (!(x2d_tolerance_m >= 0.0)) return "x2d_tolerance_m must be >= 0";
  return {};
}

ProjectionResult projectFlawStart(const FaceFit& face, Face which, double x2d_m,
                                  const ProjectionConfig& config) {
  ProjectionResult r;
  if (const std::string why = config.validate(); !why.empty()) {
    r.message = "projection config: " + why;
    return r;
  }
  if (!face.found) {
    r.message = std::string("face ") + toString(which) + " was not extracted";
    return r;
  }
  if (!std::isfinite(x2d_m) || x2d_m < -config.x2d_tolerance_m ||
      x2d_m > config.face_width_m + config.x2d_tolerance_m) {
    std::ostringstream os;
    os << "x_2d = " << x2d_m * 1e3 << " mm lies outside face " << toString(which) << " (0 to "
       << config.face_width_m * 1e3 << " mm)";
    r.message = os.str();
    return r;
  }
  double x = 0.0;
  if (config.scale == ProjectionScale::kNominal) {
    Eigen::Vector3d ridge, outward;
    if (!ridgeAndOutward(face, which, ridge, outward)) {
      r.message = std::string("face ") + toString(which) + " has no width at y_3d = 0";
      return r;
    }
    // x_2d counts from the sharp corner or the ridge, both on the planes: no inset.
    const double from_ridge = outerIsReference(which, config) ? config.face_width_m - x2d_m : x2d_m;
    x = ridge.x() + from_ridge * outward.x();
    r.width_x_m = config.face_width_m * std::abs(outward.x());
  } else {
    // Eq. (4): x_2d / L = (x_max - x'_3d) / L'  =>  Eq. (5): x'_3d = x_max - x_2d L' / L.
    // With rounded corners, face extraction puts the ridge where the two planes meet (the sharp
    // edge x_2d counts from) but the outer edge where the camera last sees the corner's arc,
    // outer_edge_inset_m short of the sharp corner: Eq. 4 then holds from the ridge to there.
    const double l_prime = face.x_max_m - face.x_min_m;
    const double r_c = config.outer_edge_inset_m;
    const double offset = outerIsReference(which, config) ? r_c : 0.0;
    const double along = (x2d_m - offset) * l_prime / (config.face_width_m - r_c);
    x = config.edge(which) == ReferenceEdge::kXMax ? face.x_max_m - along : face.x_min_m + along;
    r.width_x_m = l_prime;
  }
  // y_3d = 0 by construction (the paper: "we directly consider the y-coordinate as zero");
  // z_3d from the fitted plane.
  const double z = face.plane.zAt(x, 0.0);
  if (!std::isfinite(z)) {
    r.message = std::string("face ") + toString(which) + " plane is parallel to the view axis";
    return r;
  }
  r.ok = true;
  r.point_cam_m = Eigen::Vector3d(x, 0.0, z);
  return r;
}

double x2dFromProjected(const FaceFit& face, Face which, double x_cam_m,
                        const ProjectionConfig& config) {
  if (config.scale == ProjectionScale::kNominal) {
    Eigen::Vector3d ridge, outward;
    if (!ridgeAndOutward(face, which, ridge, outward) || !(std::abs(outward.x()) > 1e-9))
      return std::numeric_limits<double>::quiet_NaN();
    const double from_ridge = (x_cam_m - ridge.x()) / outward.x();
    return outerIsReference(which, config) ? config.face_width_m - from_ridge : from_ridge;
  }
  const double l_prime = face.x_max_m - face.x_min_m;
  const double along = config.edge(which) == ReferenceEdge::kXMax ? face.x_max_m - x_cam_m
                                                                  : x_cam_m - face.x_min_m;
  const double r_c = config.outer_edge_inset_m;
  const double offset = outerIsReference(which, config) ? r_c : 0.0;
  return offset + along * (config.face_width_m - r_c) / l_prime;  // Eq. (4) solved for x_2d
}

}  // namespace billetmark::pipeline
