#include "pipeline/projection.hpp"

#include <cmath>
#include <sstream>

namespace billetmark::pipeline {

const char* toString(ReferenceEdge e) { return e == ReferenceEdge::kXMax ? "x_max" : "x_min"; }

std::string ProjectionConfig::validate() const {
  if (!(face_width_m > 0.0) || !std::isfinite(face_width_m)) return "face_width_m must be > 0";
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
  // Eq. (4): x_2d / L = (x_max - x'_3d) / L'  =>  Eq. (5): x'_3d = x_max - x_2d L' / L.
  const double l_prime = face.x_max_m - face.x_min_m;
  const double along = x2d_m * l_prime / config.face_width_m;
  const double x = config.edge(which) == ReferenceEdge::kXMax ? face.x_max_m - along
                                                               : face.x_min_m + along;
  // y_3d = 0 by construction (the paper: "we directly consider the y-coordinate as zero");
  // z_3d from the fitted plane.
  const double z = face.plane.zAt(x, 0.0);
  if (!std::isfinite(z)) {
    r.message = std::string("face ") + toString(which) + " plane is parallel to the view axis";
    return r;
  }
  r.ok = true;
  r.point_cam_m = Eigen::Vector3d(x, 0.0, z);
  r.width_x_m = l_prime;
  return r;
}

double x2dFromProjected(const FaceFit& face, Face which, double x_cam_m,
                        const ProjectionConfig& config) {
  const double l_prime = face.x_max_m - face.x_min_m;
  const double along = config.edge(which) == ReferenceEdge::kXMax ? face.x_max_m - x_cam_m
                                                                  : x_cam_m - face.x_min_m;
  return along * config.face_width_m / l_prime;  // Eq. (4) solved for x_2d
}

}  // namespace billetmark::pipeline
