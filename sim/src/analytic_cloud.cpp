#include "sim/analytic_cloud.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <random>
#include <sstream>
#include <utility>

#include "twin_random.hpp"

namespace billetmark::sim {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;
constexpr int kMaxFrameSide = 1 << 15;

// ---- random numbers: std::mt19937_64 is fully specified; the distributions are ours ----------

std::uint64_t splitMix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

/// Two uniforms on [0, 1) with 32 random bits each, from one draw (half the generator cost).
inline std::pair<double, double> uniform01Pair(std::mt19937_64& rng) {
  const std::uint64_t x = rng();
  return {static_cast<double>(x >> 32) * 0x1.0p-32,
          static_cast<double>(x & 0xFFFFFFFFull) * 0x1.0p-32};
}

// ---- geometry --------------------------------------------------------------------------------

/// Half-space normal.dot(p) + offset <= 0, normal unit and outward.
struct HalfSpace {
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  double offset = 0.0;
  SurfaceLabel label{};
};

/// Convex solid as an intersection of at most kMaxPlanes half-spaces.
struct ConvexSolid {
  static constexpr int kMaxPlanes = 8;
  std::array<HalfSpace, kMaxPlanes> planes;
  int count = 0;
  double y_min = -kInf;  ///< y_3d extent, for skipping whole rows
  double y_max = kInf;
  double z_min = 0.0;  ///< z_3d extent
  double z_max = kInf;
  void add(const Eigen::Vector3d& n, double offset, SurfaceLabel label) {
    planes[static_cast<std::size_t>(count++)] = HalfSpace{n, offset, label};
  }
};

struct Hit {
  double t = kInf;  // ray parameter; equals depth because the ray's z component is 1
  const HalfSpace* plane = nullptr;
};

/// First entry of the ray t * r (t > 0) into the solid; keeps `best` if that is nearer.
inline void castConvex(const ConvexSolid& solid, const Eigen::Vector3d& r, Hit& best) {
  double t_in = -kInf;
  double t_out = best.t;  // nothing at or beyond the nearest hit so far can win
  const HalfSpace* entry = nullptr;
  for (int k = 0; k < solid.count; ++k) {
    const HalfSpace& h = solid.planes[static_cast<std::size_t>(k)];
    const double dn = h.normal.dot(r);
    if (dn < 0.0) {
      const double t = -h.offset / dn;
      if (t > t_in) {
        t_in = t;
        entry = &h;
      }
    } else if (dn > 0.0) {
      t_out = std::min(t_out, -h.offset / dn);
    } else if (h.offset > 0.0) {
      return;  // parallel to the plane and outside it
    }
    if (t_in >= t_out || t_out <= 0.0) {
      return;  // empty interval, or the solid is behind the camera or behind `best`
    }
  }
  if (entry == nullptr || t_in <= 0.0) {
    return;  // the camera is inside the solid: no surface seen
  }
  best.t = t_in;
  best.plane = entry;
}

Eigen::Matrix3d rollMatrixCam(double phi) {
  const double c = std::cos(phi);
  const double s = std::sin(phi);
  Eigen::Matrix3d m;
  m << c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c;
  return m;
}

Eigen::Matrix3d yawMatrixCam(double psi) {
  const double c = std::cos(psi);
  const double s = std::sin(psi);
  Eigen::Matrix3d m;
  m << c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0;
  return m;
}

/// The point where the line p0 + s * dir crosses y_3d = 0 (dir.y() != 0).
Eigen::Vector3d crossingAtY0(const Eigen::Vector3d& p0, const Eigen::Vector3d& dir) {
  return p0 - (p0.y() / dir.y()) * dir;
}

FaceTruth makeFaceTruth(const Eigen::Vector3d& normal, double offset, const Eigen::Vector3d& e1,
                        const Eigen::Vector3d& e2) {
  FaceTruth f;
  f.normal = normal;
  f.offset_m = offset;
  f.xmin_at_y0 = e1.x() <= e2.x() ? e1 : e2;
  f.xmax_at_y0 = e1.x() <= e2.x() ? e2 : e1;
  return f;
}

void addProblem(std::ostringstream& out, bool& any, const std::string& what) {
  if (any) {
    out << "; ";
  }
  out << what;
  any = true;
}

bool finite(double x) { return std::isfinite(x); }

}  // namespace

// ---- intrinsics helpers ----------------------------------------------------------------------

CameraIntrinsics centredIntrinsics(int width, int height, double fx_px, double fy_px) {
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx_px = fx_px;
  k.fy_px = fy_px;
  k.cx_px = 0.5 * (width - 1);
  k.cy_px = 0.5 * (height - 1);
  return k;
}

CameraIntrinsics croppedIntrinsics(const CameraIntrinsics& full, int width, int height) {
  CameraIntrinsics k = full;
  k.width = width;
  k.height = height;
  k.cx_px = full.cx_px - 0.5 * (full.width - width);
  k.cy_px = full.cy_px - 0.5 * (full.height - height);
  return k;
}

CameraIntrinsics resampledIntrinsics(const CameraIntrinsics& full, int width, int height) {
  const double sx = static_cast<double>(width) / full.width;
  const double sy = static_cast<double>(height) / full.height;
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx_px = full.fx_px * sx;
  k.fy_px = full.fy_px * sy;
  k.cx_px = (full.cx_px + 0.5) * sx - 0.5;
  k.cy_px = (full.cy_px + 0.5) * sy - 0.5;
  return k;
}

Eigen::Vector3d pointFromDepth(const CameraIntrinsics& k, double u, double v, double depth_m) {
  return Eigen::Vector3d((u - k.cx_px) / k.fx_px * depth_m, (v - k.cy_px) / k.fy_px * depth_m,
                         depth_m);
}

// ---- validation ------------------------------------------------------------------------------

std::string AnalyticSceneConfig::validate() const {
  std::ostringstream out;
  bool any = false;
  auto require = [&](bool ok, const std::string& what) {
    if (!ok) {
      addProblem(out, any, what);
    }
  };
  auto positive = [&](double x, const char* name) {
    require(finite(x) && x > 0.0, std::string(name) + " must be finite and > 0");
  };
  auto fraction = [&](double x, const char* name) {
    require(finite(x) && x >= 0.0 && x <= 1.0, std::string(name) + " must be in [0, 1]");
  };

  require(camera.width > 0 && camera.width <= kMaxFrameSide,
          "camera.width must be in [1, " + std::to_string(kMaxFrameSide) + "]");
  require(camera.height > 0 && camera.height <= kMaxFrameSide,
          "camera.height must be in [1, " + std::to_string(kMaxFrameSide) + "]");
  positive(camera.fx_px, "camera.fx_px");
  positive(camera.fy_px, "camera.fy_px");
  require(finite(camera.cx_px), "camera.cx_px must be finite");
  require(finite(camera.cy_px), "camera.cy_px must be finite");

  positive(billet_width_m, "billet_width_m");
  positive(ridge_depth_m, "ridge_depth_m");
  require(finite(billet_head_y_m), "billet_head_y_m must be finite");
  for (std::size_t i = 0; i < rollers.size(); ++i) {
    const std::string name = "rollers[" + std::to_string(i) + "]";
    require(finite(rollers[i].centre_y_m), name + ".centre_y_m must be finite");
    require(finite(rollers[i].length_m) && rollers[i].length_m > 0.0,
            name + ".length_m must be finite and > 0");
  }
  const double half_diagonal = billet_width_m / std::sqrt(2.0);
  require(finite(flange_height_m) && flange_height_m > -half_diagonal,
          "flange_height_m must be finite and > -billet_width_m / sqrt(2) (groove depth > 0)");
  positive(roller_half_width_m, "roller_half_width_m");
  positive(floor_depth_m, "floor_depth_m");
  if (finite(floor_depth_m) && finite(ridge_depth_m) && finite(billet_width_m)) {
    require(floor_depth_m > ridge_depth_m + 2.0 * half_diagonal,
            "floor_depth_m must lie below the nominal billet's bottom corner");
  }
  require(finite(min_range_m) && min_range_m >= 0.0, "min_range_m must be finite and >= 0");
  require(finite(max_range_m) && max_range_m > min_range_m, "max_range_m must be > min_range_m");

  require(finite(noise_sigma_m) && noise_sigma_m >= 0.0, "noise_sigma_m must be finite and >= 0");
  require(finite(quantization_step_m) && quantization_step_m >= 0.0,
          "quantization_step_m must be finite and >= 0");
  fraction(dropout_fraction, "dropout_fraction");
  require(finite(grazing_angle_rad) && grazing_angle_rad > 0.0 && grazing_angle_rad <= kPi / 2,
          "grazing_angle_rad must be in (0, pi/2]");
  positive(flying_jump_threshold_m, "flying_jump_threshold_m");
  fraction(flying_probability, "flying_probability");
  fraction(outlier_fraction, "outlier_fraction");
  require(finite(outlier_min_depth_m) && outlier_min_depth_m > 0.0,
          "outlier_min_depth_m must be finite and > 0");
  require(finite(outlier_max_depth_m) && outlier_max_depth_m >= outlier_min_depth_m,
          "outlier_max_depth_m must be finite and >= outlier_min_depth_m");
  if (dropout_enabled && outliers_enabled) {
    require(!(dropout_fraction + outlier_fraction > 1.0),
            "dropout_fraction + outlier_fraction must be <= 1");
  }
  return out.str();
}

AnalyticSceneConfig withoutSensorEffects(AnalyticSceneConfig config) {
  config.noise_enabled = false;
  config.quantization_step_m = 0.0;
  config.dropout_enabled = false;
  config.grazing_dropout_enabled = false;
  config.flying_pixels_enabled = false;
  config.outliers_enabled = false;
  return config;
}

namespace {

std::string poseProblems(const BilletPoseOffset& pose, const std::string& prefix) {
  std::ostringstream out;
  bool any = false;
  if (!(finite(pose.roll_rad) && std::abs(pose.roll_rad) < kPi / 4)) {
    addProblem(out, any, prefix + "roll_rad must be finite and |roll_rad| < pi/4");
  }
  if (!(finite(pose.yaw_rad) && std::abs(pose.yaw_rad) < kPi / 2 - 1e-6)) {
    addProblem(out, any, prefix + "yaw_rad must be finite and |yaw_rad| < pi/2");
  }
  if (!finite(pose.lateral_m)) {
    addProblem(out, any, prefix + "lateral_m must be finite");
  }
  if (!finite(pose.height_m)) {
    addProblem(out, any, prefix + "height_m must be finite");
  }
  return out.str();
}

}  // namespace

std::string validatePose(const BilletPoseOffset& pose) { return poseProblems(pose, ""); }

// ---- rendering -------------------------------------------------------------------------------

void renderAnalyticCloud(const AnalyticSceneConfig& config, const BilletPoseOffset& pose,
                         std::uint64_t seed, AnalyticCloud& out) {
  out.error.clear();
  out.pose = pose;
  out.frame.intrinsics = config.camera;
  out.frame.depth_m.clear();
  out.ideal_depth_m.clear();
  out.surface.clear();
  out.effects.clear();
  {
    std::string problems = config.validate();
    const std::string pose_problems = poseProblems(pose, "pose.");
    if (!pose_problems.empty()) {
      problems += (problems.empty() ? "" : "; ") + pose_problems;
    }
    if (!problems.empty()) {
      out.error = "invalid AnalyticSceneConfig or pose: " + problems;
      return;
    }
  }

  const CameraIntrinsics& k = config.camera;
  const double L = config.billet_width_m;
  const double h = L / std::sqrt(2.0);  // half diagonal
  const double d = config.ridge_depth_m;
  const double inv_sqrt2 = 1.0 / std::sqrt(2.0);

  // Billet: nominal face normals about the centre, then the pose offset.
  const Eigen::Vector3d c0(0.0, 0.0, d + h);
  const Eigen::Matrix3d R = yawMatrixCam(pose.yaw_rad) * rollMatrixCam(pose.roll_rad);
  const Eigen::Vector3d centre = c0 + Eigen::Vector3d(-pose.lateral_m, 0.0, -pose.height_m);
  const Eigen::Vector3d axis = R * Eigen::Vector3d::UnitY();
  auto posed = [&](const Eigen::Vector3d& q) { return Eigen::Vector3d(centre + R * q); };

  ConvexSolid billet;
  auto add_billet_face = [&](const Eigen::Vector3d& n_nominal, SurfaceLabel label) {
    const Eigen::Vector3d n = R * n_nominal;
    // Each face lies L/2 from the centre axis: n.(p - centre) = L/2.
    billet.add(n, -n.dot(centre) - 0.5 * L, label);
  };
  add_billet_face(Eigen::Vector3d(-inv_sqrt2, 0.0, -inv_sqrt2), SurfaceLabel::kFaceA);
  add_billet_face(Eigen::Vector3d(inv_sqrt2, 0.0, -inv_sqrt2), SurfaceLabel::kFaceB);
  add_billet_face(Eigen::Vector3d(-inv_sqrt2, 0.0, inv_sqrt2), SurfaceLabel::kBilletLower);
  add_billet_face(Eigen::Vector3d(inv_sqrt2, 0.0, inv_sqrt2), SurfaceLabel::kBilletLower);
  if (config.billet_head_enabled) {
    billet.add(axis, -axis.dot(centre) - config.billet_head_y_m, SurfaceLabel::kBilletHead);
  }

  // Truth.
  const HalfSpace& plane_a = billet.planes[0];
  const HalfSpace& plane_b = billet.planes[1];
  const Eigen::Vector3d ridge_p = posed(Eigen::Vector3d(0.0, 0.0, -h));
  const Eigen::Vector3d corner_a = posed(Eigen::Vector3d(-h, 0.0, 0.0));
  const Eigen::Vector3d corner_b = posed(Eigen::Vector3d(h, 0.0, 0.0));
  out.ridge_direction = axis;
  out.centre_at_y0 = crossingAtY0(centre, axis);
  out.ridge_at_y0 = crossingAtY0(ridge_p, axis);
  out.face_a =
      makeFaceTruth(plane_a.normal, plane_a.offset, crossingAtY0(corner_a, axis), out.ridge_at_y0);
  out.face_b =
      makeFaceTruth(plane_b.normal, plane_b.offset, out.ridge_at_y0, crossingAtY0(corner_b, axis));

  // Rollers: each the union of two convex halves (x <= 0 and x >= 0), fixed to the nominal billet.
  const double groove_bottom_z = d + 2.0 * h;  // nominal bottom corner
  const double flange_z = d + h - config.flange_height_m;
  const double W = config.roller_half_width_m;
  const double z_top = std::max(flange_z, groove_bottom_z - W);  // shallowest roller point
  std::vector<ConvexSolid> roller_solids;
  roller_solids.reserve(2 * config.rollers.size());
  for (const RollerPlacement& roller : config.rollers) {
    const double y0 = roller.centre_y_m - 0.5 * roller.length_m;
    const double y1 = roller.centre_y_m + 0.5 * roller.length_m;
    for (const double side : {-1.0, 1.0}) {
      ConvexSolid s;
      // Planes that reject most rays come first (castConvex returns early).
      s.add(Eigen::Vector3d(-side, 0.0, 0.0), 0.0, SurfaceLabel::kRoller);      // side * x >= 0
      s.add(Eigen::Vector3d(0.0, -1.0, 0.0), y0, SurfaceLabel::kRoller);        // y >= y0
      s.add(Eigen::Vector3d(0.0, 1.0, 0.0), -y1, SurfaceLabel::kRoller);        // y <= y1
      s.add(Eigen::Vector3d(side, 0.0, 0.0), -W, SurfaceLabel::kRoller);        // side * x <= W
      s.add(Eigen::Vector3d(0.0, 0.0, -1.0), flange_z, SurfaceLabel::kRoller);  // below flange top
      // Groove wall, coplanar with the nominal lower face: z >= groove_bottom_z - side * x.
      s.add(Eigen::Vector3d(-side * inv_sqrt2, 0.0, -inv_sqrt2), groove_bottom_z * inv_sqrt2,
            SurfaceLabel::kRoller);
      s.add(Eigen::Vector3d(0.0, 0.0, 1.0), -config.floor_depth_m, SurfaceLabel::kRoller);
      s.y_min = y0;
      s.y_max = y1;
      s.z_min = z_top;
      s.z_max = config.floor_depth_m;
      roller_solids.push_back(s);
    }
  }
  std::vector<const ConvexSolid*> row_rollers;
  row_rollers.reserve(roller_solids.size());

  const int width = k.width;
  const int height = k.height;
  const std::size_t n_pixels = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  // The truth images double as scratch: the effects pass reads noise-free neighbours.
  std::vector<double>& ideal = out.ideal_depth_m;
  std::vector<SurfaceLabel>& surface = out.surface;
  std::vector<std::uint8_t>& effects = out.effects;
  ideal.assign(n_pixels, kNaN);
  surface.assign(n_pixels, SurfaceLabel::kNone);
  effects.assign(n_pixels, 0);
  const double cos_grazing = std::cos(config.grazing_angle_rad);
  const HalfSpace floor_plane{Eigen::Vector3d(0.0, 0.0, -1.0), config.floor_depth_m,
                              SurfaceLabel::kFloor};

  // 1. Ray cast: nearest surface, range gate, grazing incidence.
  for (int v = 0; v < height; ++v) {
    const double b = (v - k.cy_px) / k.fy_px;
    row_rollers.clear();
    for (const ConvexSolid& s : roller_solids) {
      // The ray's y over the solid's depth span is b * [z_min, z_max].
      const double ya = b * s.z_min;
      const double yb = b * s.z_max;
      if (std::max(ya, yb) >= s.y_min && std::min(ya, yb) <= s.y_max) {
        row_rollers.push_back(&s);
      }
    }
    for (int u = 0; u < width; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * width + u;
      const Eigen::Vector3d r((u - k.cx_px) / k.fx_px, b, 1.0);
      Hit hit;
      if (config.floor_enabled) {
        hit.t = config.floor_depth_m;  // r.z() == 1
        hit.plane = &floor_plane;
      }
      castConvex(billet, r, hit);
      for (const ConvexSolid* s : row_rollers) {
        castConvex(*s, r, hit);
      }
      if (hit.plane == nullptr || hit.t < config.min_range_m || hit.t > config.max_range_m) {
        continue;
      }
      ideal[i] = hit.t;
      surface[i] = hit.plane->label;
      if (config.grazing_dropout_enabled &&
          std::abs(hit.plane->normal.dot(r)) < cos_grazing * r.norm()) {
        effects[i] = kEffectGrazingDropout;
      }
    }
  }

  // 2. Sensor effects, one pass in raster order. Each effect has its own stream and draws a
  // fixed number of values per pixel of a set that depends on the geometry only (noise and
  // selection: every pixel; flying: every edge pixel), so switching one effect does not change
  // the realisation of another.
  std::uint64_t seed_state = seed;
  std::mt19937_64 rng_flying(splitMix64(seed_state));
  detail::RandomStream gauss(splitMix64(seed_state));  // standard normals, as the twin draws them
  std::mt19937_64 rng_select(splitMix64(seed_state));
  const bool flying = config.flying_pixels_enabled;
  const bool noise = config.noise_enabled;
  const bool select = config.dropout_enabled || config.outliers_enabled;
  // Dropout when the selection draw falls in [0, dropout_fraction), outlier when in
  // [1 - outlier_fraction, 1): disjoint, and neither moves when the other is switched.
  const double drop_below = config.dropout_enabled ? config.dropout_fraction : -1.0;
  const double outlier_from = config.outliers_enabled && config.outlier_fraction > 0.0
                                  ? 1.0 - config.outlier_fraction
                                  : 2.0;
  const double outlier_span = config.outlier_max_depth_m - config.outlier_min_depth_m;
  const double inv_ridge = 1.0 / d;
  const double step = config.quantization_step_m;
  out.frame.depth_m.resize(n_pixels);
  float* depth_out = out.frame.depth_m.data();
  constexpr float kNoReturn = std::numeric_limits<float>::quiet_NaN();

  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * width + u;
      const double g = noise ? gauss.gaussian() : 0.0;
      const auto [u_select, u_depth] =
          select ? uniform01Pair(rng_select) : std::pair<double, double>(0.5, 0.0);
      double z = ideal[i];
      if (std::isnan(z)) {
        depth_out[i] = kNoReturn;
        continue;
      }
      // Flying pixels: where the noise-free depths of the pixel and its 4 neighbours span more
      // than the threshold, the sensor mixes the two sides.
      if (flying) {
        double lo = z;
        double hi = z;
        auto take = [&](std::size_t j) {
          const double zj = ideal[j];
          if (!std::isnan(zj)) {
            lo = std::min(lo, zj);
            hi = std::max(hi, zj);
          }
        };
        if (u > 0) take(i - 1);
        if (u + 1 < width) take(i + 1);
        if (v > 0) take(i - static_cast<std::size_t>(width));
        if (v + 1 < height) take(i + static_cast<std::size_t>(width));
        if (hi - lo > config.flying_jump_threshold_m) {
          const auto [u_pick, u_mix] = uniform01Pair(rng_flying);
          if (u_pick < config.flying_probability) {
            z = lo + u_mix * (hi - lo);
            effects[i] |= kEffectFlying;
          }
        }
      }
      if (effects[i] & kEffectGrazingDropout) {
        effects[i] = kEffectGrazingDropout;  // no return: nothing else applies
        depth_out[i] = kNoReturn;
        continue;
      }
      if (noise) {
        double sigma = config.noise_sigma_m;
        if (config.noise_grows_with_depth_squared) {
          const double rel = z * inv_ridge;
          sigma *= rel * rel;
        }
        z += sigma * g;
      }
      if (u_select < drop_below) {
        depth_out[i] = kNoReturn;
        effects[i] |= kEffectDropout;
        continue;
      }
      if (u_select >= outlier_from) {
        z = config.outlier_min_depth_m + u_depth * outlier_span;
        effects[i] |= kEffectOutlier;
      }
      if (step > 0.0) {
        z = std::round(z / step) * step;
      }
      depth_out[i] = static_cast<float>(z);
    }
  }

  if (!config.keep_ground_truth) {
    ideal.clear();  // keeps the capacity for the next frame rendered into `out`
    surface.clear();
    effects.clear();
  }
}

AnalyticCloud renderAnalyticCloud(const AnalyticSceneConfig& config, const BilletPoseOffset& pose,
                                  std::uint64_t seed) {
  AnalyticCloud out;
  renderAnalyticCloud(config, pose, seed, out);
  return out;
}

}  // namespace billetmark::sim
