#include "face_common.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>

namespace billetmark::pipeline {

namespace {
constexpr double kPi = 3.14159265358979323846;
double deg2rad(double d) { return d * kPi / 180.0; }
double rad2deg(double r) { return r * 180.0 / kPi; }

std::string fmt(double v, int precision = 1) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(precision);
  os << v;
  return os.str();
}
}  // namespace

const char* toString(FaceExtractionMethod m) {
  return m == FaceExtractionMethod::kFast ? "fast" : "paper";
}

const char* toString(FaceExtractionStatus s) {
  switch (s) {
    case FaceExtractionStatus::kOk: return "ok";
    case FaceExtractionStatus::kInvalidConfig: return "invalid_config";
    case FaceExtractionStatus::kNoCloud: return "no_cloud";
    case FaceExtractionStatus::kEmptyCrop: return "empty_crop";
    case FaceExtractionStatus::kFaceMissing: return "face_missing";
    case FaceExtractionStatus::kTooFewInliers: return "too_few_inliers";
    case FaceExtractionStatus::kBadAngle: return "bad_angle";
    case FaceExtractionStatus::kFaceOccluded: return "face_occluded";
  }
  return "unknown";
}

double FaceExtractionResult::totalMs() const {
  double t = 0.0;
  for (const auto& s : timings) t += s.ms;
  return t;
}

FaceExtractionConfig FaceExtractionConfig::decimatedBy(int step) const {
  FaceExtractionConfig c = *this;
  if (step <= 1) return c;
  const int area = step * step;
  c.normal_step_px = std::max(1, static_cast<int>(std::lround(static_cast<double>(normal_step_px) / step)));
  c.min_region_points = std::max(1, min_region_points / area);
  c.min_face_inliers = std::max(3, min_face_inliers / area);
  c.edge_max_gap_px = std::max(1, edge_max_gap_px / step);
  c.min_edge_rows = std::max(3, min_edge_rows / step);
  return c;
}

double FaceExtractionConfig::expectedFaceWidth() const {
  const double r = corner_radius_m, d = ransac_distance_m;
  if (!(r > d)) return billet_width_m;
  return billet_width_m - r + std::sqrt(2.0 * r * d - d * d);
}

std::string FaceExtractionConfig::validate() const {
  auto bad = [](double v) { return !std::isfinite(v); };
  if (bad(crop_x_min_m) || bad(crop_x_max_m) || !(crop_x_max_m > crop_x_min_m))
    return "crop_x_min_m must be below crop_x_max_m";
  if (!(crop_y_half_m > 0.0) || bad(crop_y_half_m)) return "crop_y_half_m must be > 0";
  if (!(crop_z_min_m > 0.0) || bad(crop_z_max_m) || !(crop_z_max_m > crop_z_min_m))
    return "crop_z_min_m must be > 0 and below crop_z_max_m";
  if (!(billet_width_m > 0.0) || bad(billet_width_m)) return "billet_width_m must be > 0";
  if (!(corner_radius_m >= 0.0) || !(corner_radius_m < 0.25 * billet_width_m))
    return "corner_radius_m must be in [0, billet_width_m / 4)";
  if (bad(nominal_ridge_x_m) || bad(nominal_ridge_z_m) || bad(nominal_roll_rad))
    return "nominal_ridge_x_m, nominal_ridge_z_m and nominal_roll_rad must be finite";
  if (normal_step_px < 1 || normal_step_px > 20) return "normal_step_px must be in [1, 20]";
  if (!(max_depth_jump_m > 0.0)) return "max_depth_jump_m must be > 0";
  if (normal_neighbours < 3) return "normal_neighbours must be >= 3";
  if (!(region_angle_deg > 0.0 && region_angle_deg < 90.0))
    return "region_angle_deg must be in (0, 90)";
  if (!(paper_smoothness_deg > 0.0 && paper_smoothness_deg < 90.0))
    return "paper_smoothness_deg must be in (0, 90)";
  if (!(curvature_threshold > 0.0)) return "curvature_threshold must be > 0";
  if (region_neighbours < 3) return "region_neighbours must be >= 3";
  if (min_region_points < 3) return "min_region_points must be >= 3";
  if (!(ransac_distance_m > 0.0)) return "ransac_distance_m must be > 0";
  if (ransac_iterations < 1) return "ransac_iterations must be >= 1";
  if (ransac_sample_points < 3) return "ransac_sample_points must be >= 3";
  if (!(max_face_tilt_deg > 0.0 && max_face_tilt_deg < 45.0))
    return "max_face_tilt_deg must be in (0, 45)";
  if (!(max_face_angle_error_deg > 0.0)) return "max_face_angle_error_deg must be > 0";
  if (min_face_inliers < 3) return "min_face_inliers must be >= 3";
  if (!(face_width_tolerance > 0.0 && face_width_tolerance < 1.0))
    return "face_width_tolerance must be in (0, 1)";
  if (!(edge_band_m > 0.0) || edge_band_m > crop_y_half_m)
    return "edge_band_m must be > 0 and <= crop_y_half_m";
  if (edge_max_gap_px < 0) return "edge_max_gap_px must be >= 0";
  if (min_edge_rows < 1) return "min_edge_rows must be >= 1";
  if (!(edge_quantile >= 0.5 && edge_quantile <= 1.0)) return "edge_quantile must be in [0.5, 1]";
  return {};
}

std::unique_ptr<FaceExtractor> makeFaceExtractor(FaceExtractionMethod method,
                                                 const FaceExtractionConfig& config) {
  return method == FaceExtractionMethod::kFast ? detail::makeFastFaceExtractor(config)
                                               : detail::makePaperFaceExtractor(config);
}

namespace detail {

bool fail(FaceExtractionResult& r, FaceExtractionStatus s, std::string message) {
  r.status = s;
  r.message = std::move(message);
  return false;
}

bool checkInput(const PointCloud& cloud, const FaceExtractionConfig& config,
                FaceExtractionResult& r) {
  if (const std::string why = config.validate(); !why.empty())
    return fail(r, FaceExtractionStatus::kInvalidConfig, "face extraction config: " + why);
  if (cloud.empty()) return fail(r, FaceExtractionStatus::kNoCloud, "the cloud has no points");
  if (cloud.organized() &&
      cloud.points.size() != static_cast<std::size_t>(cloud.width) * cloud.height)
    return fail(r, FaceExtractionStatus::kNoCloud, "organized cloud size is not width x height");
  r.input_points = static_cast<int>(countValid(cloud));
  if (r.input_points == 0)
    return fail(r, FaceExtractionStatus::kNoCloud, "the cloud has no valid (finite) point");
  return true;
}

bool insideCropBox(const Eigen::Vector3f& p, const FaceExtractionConfig& c) {
  return p.x() >= c.crop_x_min_m && p.x() <= c.crop_x_max_m && std::abs(p.y()) <= c.crop_y_half_m &&
         p.z() >= c.crop_z_min_m && p.z() <= c.crop_z_max_m;
}

Eigen::Vector3d nominalNormal(Face face, const FaceExtractionConfig& c) {
  // Ridge-up square: the upper faces' outward normals are 45 degrees off the vertical, A toward
  // -x_3d. Roll about world +Y acts in the camera frame as [[c,0,s],[0,1,0],[-s,0,c]].
  const double k = std::sqrt(0.5);
  const Eigen::Vector3d n0 = face == Face::kA ? Eigen::Vector3d(-k, 0.0, -k)
                                              : Eigen::Vector3d(k, 0.0, -k);
  const double cr = std::cos(c.nominal_roll_rad), sr = std::sin(c.nominal_roll_rad);
  Eigen::Matrix3d roll;
  roll << cr, 0.0, sr, 0.0, 1.0, 0.0, -sr, 0.0, cr;
  return roll * n0;
}

std::pair<int, int> assignFaces(const std::vector<Region>& regions, const FaceExtractionConfig& c) {
  const double cos_tol = std::cos(deg2rad(c.max_face_tilt_deg));
  int best[2] = {-1, -1};
  for (int f = 0; f < 2; ++f) {
    const Eigen::Vector3d expected = nominalNormal(f == 0 ? Face::kA : Face::kB, c);
    for (std::size_t i = 0; i < regions.size(); ++i) {
      if (static_cast<int>(regions[i].pixels.size()) < c.min_region_points) continue;
      if (regions[i].mean_normal.normalized().dot(expected) < cos_tol) continue;
      if (best[f] < 0 || regions[i].pixels.size() > regions[best[f]].pixels.size())
        best[f] = static_cast<int>(i);
    }
  }
  return {best[0], best[1]};
}

bool refinePlane(const PointCloud& cloud, const std::vector<int>& pixels,
                 const FaceExtractionConfig& c, FaceFit& fit, std::vector<int>& inliers) {
  for (int pass = 0; pass < 2; ++pass) {
    PlaneAccumulator acc;
    inliers.clear();
    for (int i : pixels) {
      const Eigen::Vector3d p = cloud.points[i].cast<double>();
      if (std::abs(fit.plane.signedDistance(p)) <= c.ransac_distance_m) {
        acc.add(p);
        inliers.push_back(i);
      }
    }
    if (!acc.fit(fit.plane)) return false;
  }
  double sq = 0.0;
  for (int i : inliers) {
    const double d = fit.plane.signedDistance(cloud.points[i].cast<double>());
    sq += d * d;
  }
  fit.inliers = static_cast<int>(inliers.size());
  fit.rms_m = inliers.empty() ? 0.0 : std::sqrt(sq / inliers.size());
  return true;
}

namespace {

/// Outcome of walking one row of one face out to its outer edge.
struct EdgeRow {
  double s = 0.0;        ///< distance of the edge from the ridge, along the face (m)
  bool measured = false; ///< the edge was seen (not the image border, not occluded)
};

/// The outer edge of one face, from the rows within edge_band_m of y_3d = 0: on each row, start
/// at the inlier farthest from the ridge, walk outward while pixels stay on the plane (bridging
/// dropouts), then put the edge half a pixel beyond the last inlier (the true edge lies between
/// it and the next pixel). Returns the per-row edge distances from the ridge.
std::vector<EdgeRow> walkOuterEdge(const PointCloud& cloud, const std::vector<int>& inliers,
                                   const Plane& plane, const Eigen::Vector3d& ridge0,
                                   const Eigen::Vector3d& outward, int col_step,
                                   const FaceExtractionConfig& c) {
  const int W = cloud.width;
  auto sOf = [&](const Eigen::Vector3f& p) {
    const Eigen::Vector3d q = p.cast<double>();
    return (q - plane.normal * plane.signedDistance(q) - ridge0).dot(outward);
  };
  auto onPlane = [&](const Eigen::Vector3f& p) {
    return isValidPoint(p) && std::abs(plane.signedDistance(p.cast<double>())) <= c.ransac_distance_m;
  };
  // Outermost inlier per row inside the band.
  std::vector<int> start(static_cast<std::size_t>(cloud.height), -1);
  std::vector<double> start_s(static_cast<std::size_t>(cloud.height), 0.0);
  for (int i : inliers) {
    const Eigen::Vector3f& p = cloud.points[i];
    if (std::abs(p.y()) > c.edge_band_m) continue;
    const int row = i / W;
    const double s = sOf(p);
    if (start[row] < 0 || s > start_s[row]) start[row] = i, start_s[row] = s;
  }
  std::vector<EdgeRow> rows;
  for (int row = 0; row < cloud.height; ++row) {
    if (start[row] < 0) continue;
    int col = start[row] % W, last = col, gap = 0;
    bool border = false;
    for (int next = col + col_step;; next += col_step) {
      if (next < 0 || next >= W) {
        border = true;
        break;
      }
      const Eigen::Vector3f& p = cloud.at(row, next);
      if (!isValidPoint(p)) {
        if (++gap > c.edge_max_gap_px) break;
        continue;
      }
      if (!onPlane(p)) break;
      last = next;
      gap = 0;
    }
    EdgeRow e;
    e.s = sOf(cloud.at(row, last));
    // Something nearer the camera than the plane right beyond the edge hides the face's end.
    const int beyond = last + col_step;
    bool occluded = false;
    if (!border && beyond >= 0 && beyond < W) {
      for (int k = beyond; k >= 0 && k < W && std::abs(k - last) <= c.edge_max_gap_px + 1;
           k += col_step) {
        const Eigen::Vector3f& p = cloud.at(row, k);
        if (!isValidPoint(p)) continue;
        occluded = plane.signedDistance(p.cast<double>()) > 4.0 * c.ransac_distance_m;
        break;
      }
    }
    const int inner = last - col_step;
    if (inner >= 0 && inner < W && onPlane(cloud.at(row, inner))) {
      const double step = e.s - sOf(cloud.at(row, inner));
      if (step > 0.0) e.s += 0.5 * step;
    }
    e.measured = !border && !occluded;
    rows.push_back(e);
  }
  return rows;
}

double quantile(std::vector<double> v, double q) {
  const auto k = static_cast<std::ptrdiff_t>(std::lround(q * static_cast<double>(v.size() - 1)));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[static_cast<std::size_t>(k)];
}

}  // namespace

bool finishFaces(const PointCloud& cloud, const std::vector<int>& inliers_a,
                 const std::vector<int>& inliers_b, const FaceExtractionConfig& c,
                 FaceExtractionResult& r) {
  FaceFit* faces[2] = {&r.a, &r.b};
  for (int f = 0; f < 2; ++f) {
    const Face face = f == 0 ? Face::kA : Face::kB;
    const double tilt = rad2deg(std::acos(std::clamp(
        faces[f]->plane.normal.dot(nominalNormal(face, c)), -1.0, 1.0)));
    if (tilt > c.max_face_tilt_deg)
      return fail(r, FaceExtractionStatus::kBadAngle,
                  std::string("face ") + toString(face) + " is " + fmt(tilt) +
                      " deg from its nominal orientation (limit " + fmt(c.max_face_tilt_deg) + ")");
  }
  const Eigen::Vector3d na = r.a.plane.normal, nb = r.b.plane.normal;
  const double between = rad2deg(std::acos(std::clamp(na.dot(nb), -1.0, 1.0)));
  if (std::abs(between - 90.0) > c.max_face_angle_error_deg)
    return fail(r, FaceExtractionStatus::kBadAngle,
                "faces A and B are " + fmt(between) + " deg apart, expected 90 +- " +
                    fmt(c.max_face_angle_error_deg));

  // The ridge: the intersection of the two planes, and where it crosses y_3d = 0.
  Eigen::Vector3d d = na.cross(nb).normalized();
  if (d.y() < 0.0) d = -d;
  Eigen::Matrix2d A;
  A << na.x(), na.z(), nb.x(), nb.z();
  const Eigen::Vector2d xz = A.partialPivLu().solve(
      Eigen::Vector2d(-r.a.plane.offset_m, -r.b.plane.offset_m));
  const Eigen::Vector3d ridge0(xz(0), 0.0, xz(1));

  const std::vector<int>* inliers[2] = {&inliers_a, &inliers_b};
  for (int f = 0; f < 2; ++f) {
    const Face face = f == 0 ? Face::kA : Face::kB;
    FaceFit& fit = *faces[f];
    // In the face's plane, perpendicular to the ridge, away from it: -x for A, +x for B.
    Eigen::Vector3d outward = fit.plane.normal.cross(d).normalized();
    if ((face == Face::kA) != (outward.x() < 0.0)) outward = -outward;
    const int col_step = outward.x() < 0.0 ? -1 : 1;  // x_3d grows with the column
    const std::vector<EdgeRow> rows =
        walkOuterEdge(cloud, *inliers[f], fit.plane, ridge0, outward, col_step, c);
    std::vector<double> s;
    int hidden = 0;
    for (const auto& e : rows) e.measured ? s.push_back(e.s) : void(++hidden);
    fit.edge_rows = static_cast<int>(s.size());
    if (fit.edge_rows < c.min_edge_rows)
      return fail(r, FaceExtractionStatus::kFaceOccluded,
                  std::string("face ") + toString(face) + ": outer edge seen on " +
                      std::to_string(fit.edge_rows) + " rows near y = 0 (need " +
                      std::to_string(c.min_edge_rows) + "; " + std::to_string(hidden) +
                      " rows end at the image border or behind something nearer)");
    // Mixed (flying) pixels and dropouts only ever end a row early, never late: the edge is
    // where most rows reach, an upper quantile of the per-row edges rather than their median.
    fit.width_m = quantile(s, c.edge_quantile);
    // The outer edge runs parallel to the ridge: where it crosses y_3d = 0.
    const Eigen::Vector3d on_edge = ridge0 + fit.width_m * outward;
    const Eigen::Vector3d edge0 = on_edge - (on_edge.y() / d.y()) * d;
    if (edge0.x() < ridge0.x()) {
      fit.edge_min_at_y0 = edge0, fit.edge_max_at_y0 = ridge0;
    } else {
      fit.edge_min_at_y0 = ridge0, fit.edge_max_at_y0 = edge0;
    }
    fit.x_min_m = fit.edge_min_at_y0.x();
    fit.x_max_m = fit.edge_max_at_y0.x();
    fit.width_x_m = fit.x_max_m - fit.x_min_m;
    const double expected = c.expectedFaceWidth();
    const double rel = fit.width_m / expected - 1.0;
    if (std::abs(rel) > c.face_width_tolerance)
      return fail(r, FaceExtractionStatus::kFaceOccluded,
                  std::string("face ") + toString(face) + " measures " + fmt(fit.width_m * 1e3) +
                      " mm across, the billet is " + fmt(c.billet_width_m * 1e3) + " mm" +
                      (expected != c.billet_width_m
                           ? " (" + fmt(expected * 1e3) + " mm to where its " + fmt(c.corner_radius_m * 1e3) +
                                 " mm corner leaves the plane)"
                           : std::string()) +
                      ": part of the face is hidden or another surface joined it");
  }

  // Pose: the faces' bisector gives roll, the ridge direction yaw; the centre axis sits L/2
  // inside both planes.
  BilletPoseEstimate& pose = r.pose;
  const Eigen::Vector3d up = (na + nb).normalized();
  pose.roll_rad = std::atan2(-up.x(), -up.z()) - c.nominal_roll_rad;
  pose.yaw_rad = std::atan2(d.x(), d.y());
  pose.ridge_at_y0 = ridge0;
  pose.ridge_direction = d;
  const double h = 0.5 * c.billet_width_m;
  const Eigen::Vector2d cxz = A.partialPivLu().solve(
      Eigen::Vector2d(-h - r.a.plane.offset_m, -h - r.b.plane.offset_m));
  pose.centre_at_y0 = Eigen::Vector3d(cxz(0), 0.0, cxz(1));
  const Eigen::Vector3d up0 = (nominalNormal(Face::kA, c) + nominalNormal(Face::kB, c)).normalized();
  const Eigen::Vector3d centre0 = Eigen::Vector3d(c.nominal_ridge_x_m, 0.0, c.nominal_ridge_z_m) -
                                  up0 * (c.billet_width_m * std::sqrt(0.5));
  pose.lateral_m = -(pose.centre_at_y0.x() - centre0.x());  // world +X = camera -x
  pose.height_m = -(pose.centre_at_y0.z() - centre0.z());   // world +Z = camera -z
  r.status = FaceExtractionStatus::kOk;
  r.message.clear();
  return true;
}

}  // namespace detail
}  // namespace billetmark::pipeline
