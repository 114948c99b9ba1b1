// The turn of a twisted billet's cross-sections along it, measured in one 3D frame.
#include <Eigen/Geometry>
#include <array>
#include <cmath>

#include "pipeline/face_extraction.hpp"
#include "pipeline/geometry.hpp"

namespace billetmark::pipeline {

SectionTurnRate measureSectionTurnRate(const PointCloud& cloud, const FaceExtractionResult& faces, double half_m,
                                       double inlier_m, int min_points_per_half) {
  SectionTurnRate out;
  if (!faces.ok()) {
    out.message = "the faces were not found";
    return out;
  }
  if (!(half_m > 0.0) || !(inlier_m > 0.0) || min_points_per_half < 3) {
    out.message = "half_m and inlier_m must be > 0, min_points_per_half >= 3";
    return out;
  }
  const Plane& pa = faces.a.plane;
  const Plane& pb = faces.b.plane;
  const Eigen::Vector3d d = faces.pose.ridge_direction.normalized();
  // A face's points lie below the other face's plane, from the rounded ridge to one width away.
  const double ridge_margin = 0.003;
  const double reach = 1.2 * std::sqrt(2.0) * std::max(faces.a.width_m, faces.b.width_m);
  std::array<PlaneAccumulator, 4> acc;  // A near, A far, B near, B far
  std::array<double, 4> along{0, 0, 0, 0};
  for (const Eigen::Vector3f& pf : cloud.points) {
    if (!isValidPoint(pf) || std::abs(pf.y()) > half_m) continue;
    const Eigen::Vector3d p = pf.cast<double>();
    const double da = pa.signedDistance(p), db = pb.signedDistance(p);
    int face = -1;
    if (std::abs(da) < inlier_m && db < -ridge_margin && db > -reach) face = 0;
    else if (std::abs(db) < inlier_m && da < -ridge_margin && da > -reach) face = 1;
    if (face < 0) continue;
    const int k = 2 * face + (p.y() > 0.0 ? 1 : 0);
    acc[static_cast<size_t>(k)].add(p);
    along[static_cast<size_t>(k)] += p.dot(d);
  }
  std::array<Plane, 4> planes;
  for (size_t k = 0; k < 4; ++k) {
    out.points += static_cast<int>(acc[k].n);
    if (acc[k].n < min_points_per_half || !acc[k].fit(planes[k])) {
      out.message = std::string("too few points on face ") + (k < 2 ? "A" : "B") + (k % 2 ? ", far" : ", near") +
                    " half to fit its plane";
      return out;
    }
  }
  // The sections' up direction (the faces' mean normal, across the ridge) in each half, and the
  // halves' centres along the ridge.
  auto up = [&](size_t half) {
    Eigen::Vector3d u = planes[half].normal + planes[2 + half].normal;
    u -= u.dot(d) * d;
    return u.normalized();
  };
  const Eigen::Vector3d u_near = up(0), u_far = up(1);
  const double s_near = 0.5 * (along[0] / acc[0].n + along[2] / acc[2].n);
  const double s_far = 0.5 * (along[1] / acc[1].n + along[3] / acc[3].n);
  const double ds = s_far - s_near;
  if (!(ds > 0.25 * half_m) || !u_near.allFinite() || !u_far.allFinite()) {
    out.message = "the two halves' points are not apart along the ridge";
    return out;
  }
  const double turn = std::atan2(d.dot(u_near.cross(u_far)), u_near.dot(u_far));
  out.rad_per_m = turn / ds;
  out.ok = true;
  return out;
}

}  // namespace billetmark::pipeline
