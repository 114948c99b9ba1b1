#include "render/renderer.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <thread>
#include <type_traits>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <utility>

#include "camera_model.hpp"
#include "clutter.hpp"
#include "gl_backend.hpp"
#include "mt_sensor.hpp"
#include "render/billet_surface.hpp"
#include "rng.hpp"
#include "scene_mesh.hpp"
#include "texture_field.hpp"

namespace billetmark::render {
namespace {

using detail::GpuVertex;
using detail::Mesh;
using detail::MeshVertex;

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kChunkM = 0.02;         // billets are culled in chunks this long
constexpr double kDecalLiftM = 1.0e-4;   // decals float this far above the surface
constexpr double kDepthNearM = 0.02;     // near plane of the 3D camera and its projector
constexpr float kUncovered = -1.0e9f;    // MT clear value: no surface drawn there
constexpr int kRollerSegments = 48;

// Stream ids of the per-frame randomness (rng.hpp keys).
enum Stream : std::uint64_t {
  kStreamMtSurface = 1,  // the MT sensor noise (mt_sensor.cpp)
  kStreamMtDecal = 2,
  kStreamDepthIntensity = 3,
  kStreamDepthDecal = 4,
  kStreamDepthModel = 5,
  kStreamMtUncovered = 6,  // retired (was: dark pixels drawn apart); kept so that ids stay stable
};

// Decal kinds (shaders.cpp).
enum DecalKind : std::uint32_t {
  kDecalFlaw = 1,
  kDecalScratch = 2,
  kDecalClump = 3,
  kDecalSpeck = 4,
  kDecalGlow = 5,
  kDecalChalk = 6,
  kDecalCrack = 11,
  kDecalWet = 12,
};

// ---- small helpers ------------------------------------------------------------------------------

/// Stage timings (wall and process CPU) on stderr when BILLETMARK_RENDER_PROFILE is set.
class StageClock {
 public:
  explicit StageClock(const char* what) : what_(what), on_(std::getenv("BILLETMARK_RENDER_PROFILE") != nullptr) {
    last_ = std::chrono::steady_clock::now();
    last_cpu_ = cpuMs();
  }
  bool on() const { return on_; }
  void mark(const char* stage) {
    if (!on_) return;
    const auto now = std::chrono::steady_clock::now();
    const double cpu = cpuMs();
    std::fprintf(stderr, "%s %-12s %7.2f ms wall %7.2f ms cpu\n", what_, stage,
                 std::chrono::duration<double, std::milli>(now - last_).count(), cpu - last_cpu_);
    last_ = now;
    last_cpu_ = cpu;
  }

 private:
  static double cpuMs() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
  }
  const char* what_;
  bool on_;
  std::chrono::steady_clock::time_point last_;
  double last_cpu_ = 0.0;
};

template <typename F>
void parallelFor(int n, int threads, F&& f) {
  threads = std::clamp(threads, 1, std::max(1, n));
  if (threads == 1) {
    f(0, n);
    return;
  }
  const int chunk = (n + threads - 1) / threads;
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) {
    const int b = t * chunk;
    const int e = std::min(n, b + chunk);
    if (b < e) pool.emplace_back([&f, b, e] { f(b, e); });
  }
  f(0, std::min(n, chunk));
  for (std::thread& th : pool) th.join();
}

std::string joinProblems(const std::string& a, const std::string& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  return a + "; " + b;
}

/// View frustum in the camera frame: x / z in [xl, xr], y / z in [yt, yb], z >= near.
struct Frustum {
  double xl = -1.0;
  double xr = 1.0;
  double yt = -1.0;
  double yb = 1.0;
  double near = 0.05;
  bool sphere(const Eigen::Vector3d& c, double r) const {
    if (c.z() + r < near) return false;
    if ((c.x() - xl * c.z()) / std::sqrt(1.0 + xl * xl) < -r) return false;
    if ((xr * c.z() - c.x()) / std::sqrt(1.0 + xr * xr) < -r) return false;
    if ((c.y() - yt * c.z()) / std::sqrt(1.0 + yt * yt) < -r) return false;
    if ((yb * c.z() - c.y()) / std::sqrt(1.0 + yb * yb) < -r) return false;
    return true;
  }
  void widen(double fraction) {
    const double wx = (xr - xl) * fraction;
    const double wy = (yb - yt) * fraction;
    xl -= wx;
    xr += wx;
    yt -= wy;
    yb += wy;
  }
};

Frustum mtFrustum(const MtCameraConfig& c) {
  const sim::CameraIntrinsics& k = c.intrinsics;
  Frustum f;
  f.near = c.near_clip_m;
  f.xl = f.yt = kInf;
  f.xr = f.yb = -kInf;
  const int n = 16;
  auto take = [&](double u, double v) {
    const double xd = (u - k.cx_px) / k.fx_px;
    const double yd = (v - k.cy_px) / k.fy_px;
    const double rd = std::hypot(xd, yd);
    double scale = 1.0;
    if (rd > 0.0 && (c.k1 != 0.0 || c.k2 != 0.0)) {
      const double ru = detail::RadialDistortion::undistortRadius(c.k1, c.k2, rd);
      if (std::isfinite(ru)) scale = ru / rd;
    }
    f.xl = std::min(f.xl, xd * scale);
    f.xr = std::max(f.xr, xd * scale);
    f.yt = std::min(f.yt, yd * scale);
    f.yb = std::max(f.yb, yd * scale);
  };
  for (int i = 0; i <= n; ++i) {
    const double u = -0.5 + (k.width) * static_cast<double>(i) / n;
    const double v = -0.5 + (k.height) * static_cast<double>(i) / n;
    take(u, -0.5);
    take(u, k.height - 0.5);
    take(-0.5, v);
    take(k.width - 0.5, v);
  }
  f.widen(0.02);
  return f;
}

Frustum depthFrustum(const DepthCameraConfig& c) {
  const sim::CameraIntrinsics& k = c.intrinsics;
  Frustum f;
  f.near = kDepthNearM;
  f.xl = (-0.5 - k.cx_px) / k.fx_px;
  f.xr = (k.width - 0.5 - k.cx_px) / k.fx_px;
  f.yt = (-0.5 - k.cy_px) / k.fy_px;
  f.yb = (k.height - 0.5 - k.cy_px) / k.fy_px;
  f.widen(0.02);
  return f;
}

using Intervals = std::vector<std::pair<double, double>>;

/// Along-intervals of billet `b` whose chunks touch the frustum grown by `extra`: a chunk is
/// culled when the 8 corners of its section's bounding square (both ends) are all outside one
/// frustum plane.
Intervals visibleIntervals(const BilletInstance& b, const Eigen::Isometry3d& T_cw, const Frustum& f,
                           double extra) {
  Intervals out;
  const sim::BilletGeometry& g = b.geometry;
  const double len = g.length_m;
  const int n = std::max(1, static_cast<int>(std::ceil(len / kChunkM)));
  const double h = g.width_m / std::sqrt(2.0);
  // Section corners of the straight billet in B (ridge, +X, bottom, -X), deformed per chunk end.
  const Eigen::Vector3d corners[4] = {{0.0, 0.0, 0.0}, {h, 0.0, -h}, {0.0, 0.0, -2.0 * h}, {-h, 0.0, -h}};
  const Eigen::Isometry3d T_cb = T_cw * b.T_world_billet;
  std::vector<std::array<Eigen::Vector3d, 4>> ends(static_cast<std::size_t>(n) + 1);
  for (int i = 0; i <= n; ++i) {
    const double a = std::min(len, i * kChunkM);
    for (int c = 0; c < 4; ++c) {
      ends[static_cast<std::size_t>(i)][static_cast<std::size_t>(c)] =
          T_cb * sim::deformBilletPoint(g, corners[c] + Eigen::Vector3d(0.0, -a, 0.0));
    }
  }
  // Inward plane normals (through the origin) and the near plane.
  const Eigen::Vector3d planes[4] = {Eigen::Vector3d(1.0, 0.0, -f.xl).normalized(),
                                     Eigen::Vector3d(-1.0, 0.0, f.xr).normalized(),
                                     Eigen::Vector3d(0.0, 1.0, -f.yt).normalized(),
                                     Eigen::Vector3d(0.0, -1.0, f.yb).normalized()};
  bool open = false;
  for (int i = 0; i < n; ++i) {
    bool culled = false;
    for (int p = 0; p < 5 && !culled; ++p) {
      bool all_out = true;
      for (int e = 0; e < 2 && all_out; ++e) {
        for (const Eigen::Vector3d& q : ends[static_cast<std::size_t>(i + e)]) {
          const double dist = p < 4 ? planes[p].dot(q) : q.z() - f.near;
          if (dist >= -extra) {
            all_out = false;
            break;
          }
        }
      }
      culled = all_out;
    }
    const double a0 = i * kChunkM;
    const double a1 = std::min(len, a0 + kChunkM);
    if (!culled) {
      if (open) {
        out.back().second = a1;
      } else {
        out.emplace_back(a0, a1);
        open = true;
      }
    } else {
      open = false;
    }
  }
  return out;
}

struct BilletView {
  int index = 0;
  Intervals intervals;
  double lo = 0.0;  ///< union bounds of the intervals
  double hi = 0.0;
  bool overlaps(double a0, double a1) const {
    for (const auto& iv : intervals) {
      if (a1 >= iv.first && a0 <= iv.second) return true;
    }
    return false;
  }
};

std::vector<BilletView> billetViews(const SceneState& scene, const Eigen::Isometry3d& T_cw,
                                    const Frustum& f, double extra) {
  std::vector<BilletView> views;
  for (std::size_t i = 0; i < scene.billets.size(); ++i) {
    BilletView v;
    v.index = static_cast<int>(i);
    v.intervals = visibleIntervals(scene.billets[i], T_cw, f, extra);
    if (v.intervals.empty()) continue;
    v.lo = v.intervals.front().first;
    v.hi = v.intervals.back().second;
    views.push_back(std::move(v));
  }
  return views;
}

bool rollerVisible(const RollerGeometry& r, const Eigen::Isometry3d& T_cw, const Frustum& f,
                   double extra) {
  const double rf = r.groove_radius_m + r.groove_depth_m;
  const double radius = std::hypot(r.half_width_m, rf) + extra;
  return f.sphere(T_cw * Eigen::Vector3d(r.centre_x_m, r.y_m, r.z_m), radius);
}

/// XY bounds of the floor seen through the frustum (rays through its border), clamped to the
/// floor's extent; false when no ray reaches the floor.
bool floorFootprint(const FloorPlane& floor, const Eigen::Isometry3d& T_wc, const Frustum& f,
                    double margin, double& x0, double& x1, double& y0, double& y1) {
  x0 = y0 = kInf;
  x1 = y1 = -kInf;
  bool any = false;
  const Eigen::Vector3d o = T_wc.translation();
  const int n = 12;
  const double far_m = 200.0;
  auto take = [&](double x, double y) {
    const Eigen::Vector3d d = T_wc.linear() * Eigen::Vector3d(x, y, 1.0);
    Eigen::Vector3d hit;
    if (d.z() < -1e-9 && o.z() > floor.z_m) {
      const double t = (floor.z_m - o.z()) / d.z();
      hit = o + std::min(t, far_m / d.norm()) * d;
      any = any || t > 0.0;
    } else {
      hit = o + (far_m / d.norm()) * d;
    }
    x0 = std::min(x0, hit.x());
    x1 = std::max(x1, hit.x());
    y0 = std::min(y0, hit.y());
    y1 = std::max(y1, hit.y());
  };
  for (int i = 0; i <= n; ++i) {
    const double x = f.xl + (f.xr - f.xl) * i / n;
    const double y = f.yt + (f.yb - f.yt) * i / n;
    take(x, f.yt);
    take(x, f.yb);
    take(f.xl, y);
    take(f.xr, y);
  }
  if (!any) return false;
  const double e = floor.half_extent_m;
  x0 = std::max(x0 - margin, -e);
  x1 = std::min(x1 + margin, e);
  y0 = std::max(y0 - margin, -e);
  y1 = std::min(y1 + margin, e);
  return x1 > x0 && y1 > y0;
}

// ---- texture parameters ---------------------------------------------------------------------

/// Quantile of the shader's value noise (for the grinding coverage threshold).
double valueNoiseQuantile(double q) {
  static const std::vector<float> sorted = [] {
    // The ground field's distribution (texture_field.cpp's value noise).
    std::vector<float> v;
    detail::KeyedRng rng(12345);
    const int n = 1 << 16;
    v.reserve(n);
    for (int i = 0; i < n; ++i) {
      const double qx = rng.uniform(-500.0, 500.0);
      const double qy = rng.uniform(-500.0, 500.0);
      v.push_back(static_cast<float>(detail::valueNoise(qx, qy, 0xb5297a4du)));
    }
    std::sort(v.begin(), v.end());
    return v;
  }();
  if (q <= 0.0) return -1.0;
  if (q >= 1.0) return 2.0;
  return sorted[static_cast<std::size_t>(q * (sorted.size() - 1))];
}

struct TextureUniforms {
  float tex0[4];
  float tex1[4];
};

TextureUniforms textureUniforms(const SurfaceAppearance& a, double footprint_m) {
  TextureUniforms t{};
  t.tex0[0] = static_cast<float>(1.0 / a.mill_scale_size_m);
  t.tex0[1] = static_cast<float>(a.mill_scale_contrast);
  t.tex0[2] = static_cast<float>(valueNoiseQuantile(1.0 - a.grinding_coverage));
  t.tex0[3] = static_cast<float>(a.grinding_contrast);
  t.tex1[0] = static_cast<float>(1.0 / a.grinding_pitch_m);
  t.tex1[1] = static_cast<float>(a.grain_contrast * detail::grainContrastFactor(footprint_m / a.grain_size_m));
  t.tex1[2] = static_cast<float>(1.0 / a.grain_size_m);
  t.tex1[3] = 0.0f;  // unused
  return t;
}

struct BilletSeeds {
  std::uint32_t texture = 0;
  float gdir[2] = {1.0f, 0.0f};
};

BilletSeeds billetSeeds(const sim::BilletGeometry& g) {
  BilletSeeds s;
  s.texture = detail::seed32(g.texture_seed);
  const double angle = detail::unitFromBits(detail::mix64(g.texture_seed ^ 0x6772696e64ull)) * kPi;
  s.gdir[0] = static_cast<float>(std::cos(angle));
  s.gdir[1] = static_cast<float>(std::sin(angle));
  return s;
}

// ---- per-camera vertex makers ---------------------------------------------------------------

struct MtMaker {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  const MtCameraConfig* cam = nullptr;
  detail::RadialDistortion dist;
  double signal = 1.0;  // sensitivity * exposure
  struct Lamp {
    Eigen::Vector3d pos;
    Eigen::Vector3d aim;
    double exponent;
    double power;
  };
  std::vector<Lamp> lamps;
  double e_ref = 1.0;
  double r_corner2 = 1.0;

  void init(const MtCameraConfig& c) {
    cam = &c;
    const Eigen::Isometry3d T_cw = c.T_world_camera.inverse();
    R = T_cw.linear();
    t = T_cw.translation();
    dist = detail::RadialDistortion::forCamera(c.intrinsics, c.k1, c.k2);
    signal = c.sensitivity_e_per_s * c.exposure_s;
    lamps.clear();
    const Eigen::Vector3d target(0.0, 0.0, c.uv_aim_distance_m);
    for (const UvLamp& l : c.uv_lamps) {
      Eigen::Vector3d aim = target - l.position_cam_m;
      if (aim.norm() <= 0.0) aim = Eigen::Vector3d::UnitZ();
      lamps.push_back({l.position_cam_m, aim.normalized(), l.beam_exponent, l.relative_power});
    }
    e_ref = 1.0;
    const double e = irradiance(target, Eigen::Vector3d(0.0, 0.0, -1.0));
    e_ref = e > 0.0 ? e : 1.0;
    const sim::CameraIntrinsics& k = c.intrinsics;
    r_corner2 = 0.0;
    for (const double u : {-0.5, k.width - 0.5}) {
      for (const double v : {-0.5, k.height - 0.5}) {
        r_corner2 = std::max(r_corner2, (u - k.cx_px) * (u - k.cx_px) + (v - k.cy_px) * (v - k.cy_px));
      }
    }
  }
  double irradiance(const Eigen::Vector3d& pc, const Eigen::Vector3d& nc) const {
    if (!cam->uv_nonuniformity_enabled) return 1.0;
    double e = 0.0;
    for (const Lamp& l : lamps) {
      const Eigen::Vector3d d = pc - l.pos;
      const double d2 = d.squaredNorm();
      if (d2 <= 0.0) continue;
      const Eigen::Vector3d dir = d / std::sqrt(d2);
      const double cb = std::max(0.0, dir.dot(l.aim));
      const double ci = std::max(0.0, -nc.dot(dir));
      e += l.power * std::pow(cb, l.exponent) * ci / d2;
    }
    return e / e_ref;
  }
  /// Fills clip, misc[0] (electrons per unit radiance) and local[2] (pixel footprint).
  void make(const Eigen::Vector3d& pw, const Eigen::Vector3d& nw, GpuVertex& v) const {
    const sim::CameraIntrinsics& k = cam->intrinsics;
    const Eigen::Vector3d pc = R * pw + t;
    const Eigen::Vector3d nc = R * nw;
    const double z = pc.z();
    const double near = cam->near_clip_m;
    double u = k.cx_px;
    double w = k.cy_px;
    if (z > 0.5 * near) {
      const Eigen::Vector2d xy = dist.apply(Eigen::Vector2d(pc.x() / z, pc.y() / z));
      u = k.fx_px * xy.x() + k.cx_px;
      w = k.fy_px * xy.y() + k.cy_px;
      v.clip[0] = static_cast<float>((2.0 * (u + 0.5) / k.width - 1.0) * z);
      v.clip[1] = static_cast<float>((2.0 * (w + 0.5) / k.height - 1.0) * z);
    } else {
      v.clip[0] = static_cast<float>(2.0 * (k.fx_px * pc.x() + (k.cx_px + 0.5) * z) / k.width - z);
      v.clip[1] = static_cast<float>(2.0 * (k.fy_px * pc.y() + (k.cy_px + 0.5) * z) / k.height - z);
    }
    v.clip[2] = static_cast<float>(near);
    v.clip[3] = static_cast<float>(z);
    double vig = 1.0;
    if (cam->vignetting_enabled) {
      const double r2 = ((u - k.cx_px) * (u - k.cx_px) + (w - k.cy_px) * (w - k.cy_px)) / r_corner2;
      vig = std::max(0.0, 1.0 - cam->vignetting_corner_falloff * r2);
    }
    v.misc[0] = static_cast<float>(signal * irradiance(pc, nc) * vig);
    v.local[2] = static_cast<float>(std::max(z, near) / k.fx_px);
  }
  Eigen::Vector3d camPoint(const Eigen::Vector3d& pw) const { return R * pw + t; }
};

struct DepthMaker {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  const DepthCameraConfig* cam = nullptr;
  Eigen::Vector3d baseline;
  // Projector pinhole (set after the vertices are known).
  double pfx = 1.0, pfy = 1.0, pcx = 0.0, pcy = 0.0;
  int pw = 1, ph = 1;

  void init(const DepthCameraConfig& c) {
    cam = &c;
    const Eigen::Isometry3d T_cw = c.T_world_camera.inverse();
    R = T_cw.linear();
    t = T_cw.translation();
    baseline = c.projector_offset_cam_m;
    pw = c.shadow_map_width;
    ph = c.shadow_map_height;
  }
  /// Fills clip, misc (irradiance, cos camera, cos projector) and local[2]; returns the point in
  /// the projector frame.
  Eigen::Vector3d make(const Eigen::Vector3d& pw_, const Eigen::Vector3d& nw, GpuVertex& v) const {
    const sim::CameraIntrinsics& k = cam->intrinsics;
    const Eigen::Vector3d pc = R * pw_ + t;
    const Eigen::Vector3d nc = R * nw;
    const double z = pc.z();
    v.clip[0] = static_cast<float>(2.0 * (k.fx_px * pc.x() + (k.cx_px + 0.5) * z) / k.width - z);
    v.clip[1] = static_cast<float>(2.0 * (k.fy_px * pc.y() + (k.cy_px + 0.5) * z) / k.height - z);
    v.clip[2] = static_cast<float>(kDepthNearM);
    v.clip[3] = static_cast<float>(z);
    const Eigen::Vector3d d = pc - baseline;
    const double dist = d.norm();
    const double pn = pc.norm();
    const double cos_p = dist > 0.0 ? -nc.dot(d) / dist : 0.0;
    const double cos_c = pn > 0.0 ? -nc.dot(pc) / pn : 0.0;
    const double ref = cam->noise_reference_depth_m;
    v.misc[0] = static_cast<float>(dist > 0.0 ? std::max(0.0, cos_p) * (ref * ref) / (dist * dist) : 0.0);
    v.misc[1] = static_cast<float>(cos_c);
    v.misc[2] = static_cast<float>(cos_p);
    v.local[2] = static_cast<float>(std::max(z, kDepthNearM) / k.fx_px);
    return d;
  }
  void projectorClip(const Eigen::Vector3d& d, GpuVertex& v) const {
    const double z = d.z();
    v.pclip[0] = static_cast<float>(2.0 * (pfx * d.x() + (pcx + 0.5) * z) / pw - z);
    v.pclip[1] = static_cast<float>(2.0 * (pfy * d.y() + (pcy + 0.5) * z) / ph - z);
    v.pclip[2] = static_cast<float>(kDepthNearM);
    v.pclip[3] = static_cast<float>(z);
  }
};

// ---- decals ---------------------------------------------------------------------------------

struct DecalSpec {
  std::uint32_t kind = 0;
  std::uint32_t seed = 0;
  std::uint32_t noise_key = 0;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  ///< sheet point of local (0, 0)
  Eigen::Vector2d axis = Eigen::Vector2d(0.0, 1.0);  ///< sheet direction of local v (unit)
  double u0 = 0.0, u1 = 0.0, v0 = 0.0, v1 = 0.0;     ///< local extent, m
  double step_u = 1.0, step_v = 1.0;                  ///< tessellation, m
  float params[4] = {0.0f, 0.0f, 0.0f, 0.0f};
  float length = 0.0f;
};

/// Whether sheet range [p0, p1] crosses a rounded corner (needs fine tessellation across).
bool crossesCorner(const sim::BilletGeometry& g, double p0, double p1) {
  const double L = g.width_m;
  const double r = std::max(g.corner_radius_m, 1e-6);
  for (int k = -1; k <= 3; ++k) {
    if (p1 >= k * L - r && p0 <= k * L + r) return true;
  }
  return false;
}

/// Local u samples of a decal across [u0, u1] in steps of at most `step`, and of at most `fine`
/// where the sheet's perimeter coordinate (origin_p + sign * u) lies on a rounded corner (so that
/// the decal follows the arc: its chords stay well within kDecalLiftM of it).
std::vector<double> acrossSamples(const sim::BilletGeometry& g, double origin_p, double sign, double u0, double u1,
                                  double step, double fine) {
  std::vector<double> cuts{u0, u1};
  const double L = g.width_m;
  const double r = std::max(g.corner_radius_m, 1e-6);
  for (int k = -1; k <= 3; ++k) {
    for (const double edge : {k * L - r, k * L + r}) {
      const double u = (edge - origin_p) * sign;
      if (u > u0 && u < u1) cuts.push_back(u);
    }
  }
  std::sort(cuts.begin(), cuts.end());
  std::vector<double> out{u0};
  for (std::size_t i = 0; i + 1 < cuts.size(); ++i) {
    const double a = cuts[i];
    const double b = cuts[i + 1];
    if (!(b > a)) continue;
    const double mid_p = origin_p + sign * 0.5 * (a + b);
    const double h = crossesCorner(g, mid_p, mid_p) ? std::min(step, fine) : step;
    const int n = std::clamp(static_cast<int>(std::ceil((b - a) / h - 1e-9)), 1, 512);
    for (int j = 1; j <= n; ++j) out.push_back(a + (b - a) * j / n);
  }
  return out;
}

/// Appends a decal's grid. `make(p_world, n_world, vertex)` fills the camera-dependent fields.
template <typename Make>
void appendDecal(const BilletInstance& b, const DecalSpec& d, Make&& make, std::vector<GpuVertex>& verts,
                 std::vector<std::uint32_t>& idx, std::vector<Eigen::Vector3d>& pts,
                 std::vector<Eigen::Vector3d>& nrm, std::vector<double>& us) {
  const Eigen::Vector2d perp(d.axis.y(), -d.axis.x());
  // Fine across where the decal may bend over a corner.
  const Eigen::Vector2d c0 = d.origin + d.u0 * perp + d.v0 * d.axis;
  const Eigen::Vector2d c1 = d.origin + d.u1 * perp + d.v1 * d.axis;
  const Eigen::Vector2d c2 = d.origin + d.u0 * perp + d.v1 * d.axis;
  const Eigen::Vector2d c3 = d.origin + d.u1 * perp + d.v0 * d.axis;
  const double pmin = std::min({c0.x(), c1.x(), c2.x(), c3.x()});
  const double pmax = std::max({c0.x(), c1.x(), c2.x(), c3.x()});
  double su = d.step_u;
  double sv = d.step_v;
  const double fine = std::max(1e-3, b.geometry.corner_radius_m / 3.0);
  const bool along = std::abs(d.axis.x()) < 1e-12;  // u runs along the perimeter alone
  us.clear();
  if (along) {
    // Fine on the arcs only; the flat parts keep the decal's own step.
    us = acrossSamples(b.geometry, d.origin.x(), perp.x(), d.u0, d.u1, su, fine);
  } else {
    if (crossesCorner(b.geometry, pmin, pmax)) {
      // Refine the local direction(s) that run across the corner (the perimeter's).
      if (std::abs(perp.x()) > 1e-9) su = std::min(su, fine / std::abs(perp.x()));
      if (std::abs(d.axis.x()) > 1e-9) sv = std::min(sv, fine / std::abs(d.axis.x()));
    }
    const int n = std::clamp(static_cast<int>(std::ceil((d.u1 - d.u0) / su)), 1, 512);
    for (int i = 0; i <= n; ++i) us.push_back(d.u0 + (d.u1 - d.u0) * i / n);
  }
  const int nu = static_cast<int>(us.size()) - 1;
  const int nv = std::clamp(static_cast<int>(std::ceil((d.v1 - d.v0) / sv)), 1, 8192);
  const std::uint32_t first = static_cast<std::uint32_t>(verts.size());
  pts.clear();
  nrm.clear();
  for (int j = 0; j <= nv; ++j) {
    const double v = d.v0 + (d.v1 - d.v0) * j / nv;
    for (const double u : us) {
      const Eigen::Vector2d s = d.origin + u * perp + v * d.axis;
      Eigen::Vector3d n;
      const Eigen::Vector3d p = detail::billetPointWorld(b, s.x(), s.y(), &n) + kDecalLiftM * n;
      GpuVertex gv{};
      make(p, n, gv);
      gv.surf[0] = static_cast<float>(s.x());
      gv.surf[1] = static_cast<float>(s.y());
      gv.local[0] = static_cast<float>(u);
      gv.local[1] = static_cast<float>(v);
      gv.local[3] = d.length;
      std::memcpy(gv.params, d.params, sizeof gv.params);
      gv.ids[0] = d.kind;
      gv.ids[1] = d.seed;
      gv.ids[2] = d.noise_key;
      verts.push_back(gv);
      pts.push_back(p);
      nrm.push_back(n);
    }
  }
  const int cols = nu + 1;
  auto tri = [&](int a, int bb, int c) {
    const Eigen::Vector3d g = (pts[bb] - pts[a]).cross(pts[c] - pts[a]);
    if (g.squaredNorm() == 0.0) return;
    if (g.dot(nrm[a] + nrm[bb] + nrm[c]) < 0.0) std::swap(bb, c);
    idx.push_back(first + a);
    idx.push_back(first + bb);
    idx.push_back(first + c);
  };
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      const int v00 = j * cols + i;
      tri(v00, v00 + cols, v00 + 1);
      tri(v00 + cols, v00 + cols + 1, v00 + 1);
    }
  }
}

/// Chalk stroke -> polyline in sheet coordinates, near-collinear points dropped (0.1 mm).
std::vector<Eigen::Vector2d> chalkSheetPolyline(const BilletInstance& b, const sim::ChalkStroke& c) {
  std::vector<Eigen::Vector2d> raw;
  raw.reserve(c.points.size());
  for (const Eigen::Vector3d& p : c.points) raw.push_back(surfaceCoordOf(b.geometry, p));
  if (raw.size() <= 2) return raw;
  // Douglas-Peucker, iterative.
  std::vector<char> keep(raw.size(), 0);
  keep.front() = keep.back() = 1;
  std::vector<std::pair<std::size_t, std::size_t>> stack{{0, raw.size() - 1}};
  while (!stack.empty()) {
    const auto [a, z] = stack.back();
    stack.pop_back();
    const Eigen::Vector2d d = raw[z] - raw[a];
    const double len = d.norm();
    double worst = 0.0;
    std::size_t at = a;
    for (std::size_t i = a + 1; i < z; ++i) {
      const Eigen::Vector2d q = raw[i] - raw[a];
      const double dist = len > 0.0 ? std::abs(d.x() * q.y() - d.y() * q.x()) / len : q.norm();
      if (dist > worst) {
        worst = dist;
        at = i;
      }
    }
    if (worst > 1e-4) {
      keep[at] = 1;
      stack.emplace_back(a, at);
      stack.emplace_back(at, z);
    }
  }
  std::vector<Eigen::Vector2d> out;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    if (keep[i]) out.push_back(raw[i]);
  }
  return out;
}

/// One chalk decal per polyline segment (round caps at the stroke's ends), or a dot.
template <typename Emit>
void chalkDecals(const BilletInstance& b, const sim::ChalkStroke& stroke, std::uint64_t id_base,
                 float radiance, double fp, double step, const BilletView& view, Emit&& emit) {
  const std::vector<Eigen::Vector2d> pl = chalkSheetPolyline(b, stroke);
  if (pl.empty()) return;
  const double w = stroke.width_m;
  const double margin = 0.5 * w + 2.0 * fp;
  auto spec = [&](std::size_t k, const Eigen::Vector2d& a, const Eigen::Vector2d& z, bool cap0,
                  bool cap1) {
    if (!view.overlaps(std::min(a.y(), z.y()) - margin, std::max(a.y(), z.y()) + margin)) return;
    DecalSpec d;
    d.kind = kDecalChalk;
    const std::uint64_t id = detail::hashAt(id_base, k);
    d.seed = detail::seed32(id);
    d.origin = a;
    const Eigen::Vector2d dir = z - a;
    const double len = dir.norm();
    d.axis = len > 0.0 ? Eigen::Vector2d(dir / len) : Eigen::Vector2d(0.0, 1.0);
    d.u0 = -margin;
    d.u1 = margin;
    d.v0 = cap0 ? -margin : 0.0;
    d.v1 = cap1 ? len + margin : len;
    d.step_u = 2.0 * margin;
    d.step_v = step;
    d.params[0] = radiance;
    d.params[1] = static_cast<float>(w);
    d.params[2] = cap0 ? 1.0f : 0.0f;
    d.params[3] = cap1 ? 1.0f : 0.0f;
    d.length = static_cast<float>(len);
    emit(d, id);
  };
  if (pl.size() == 1) {
    spec(0, pl[0], pl[0], true, true);
    return;
  }
  for (std::size_t k = 0; k + 1 < pl.size(); ++k) {
    spec(k, pl[k], pl[k + 1], k == 0, k + 2 == pl.size());
  }
}

// ---- the MT draw: where the billet certainly hides the rollers and the floor -------------------

/// A rectangle of pixels [x0, x1) x [y0, y1) (window coordinates: pixel (u, v) is window (u, v)).
struct PixelRect {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return x1 <= x0 || y1 <= y0; }
};

/// Pixels that front-facing billet triangles certainly cover and where every roller and floor
/// triangle is certainly behind the billet: drawing the rollers and the floor there changes
/// nothing (the billet is drawn first, the depth test rejects them). Empty when that cannot be
/// shown. Conservative: coverage from the triangles' spans on each pixel row's centre line, spans
/// merged only where they meet exactly (a shared edge; a crack or T-junction ends the run), a
/// pixel of margin; depth from the vertices' w (the interpolated depth lies between the vertices'),
/// any triangle with a vertex at or before the near plane counting as in front everywhere.
/// Scratch storage of billetHidesBand, kept between frames.
struct BandScratch {
  std::vector<std::vector<std::pair<double, double>>> spans;
  std::vector<int> L, R;
  std::vector<std::array<double, 3>> poly, next;
};

PixelRect billetHidesBand(const std::vector<GpuVertex>& verts, const std::vector<std::uint32_t>& idx,
                          std::size_t billet_end, std::size_t others_end, int W, int H, double near,
                          BandScratch& scratch) {
  struct P {
    double x, y, w;
  };
  auto win = [&](std::uint32_t i, P& q) {
    const GpuVertex& v = verts[i];
    const double w = v.clip[3];
    if (!(w > near)) return false;
    q = {(v.clip[0] / w + 1.0) * 0.5 * W, (v.clip[1] / w + 1.0) * 0.5 * H, w};
    return std::isfinite(q.x) && std::isfinite(q.y);
  };
  // Spans of front-facing (clockwise in window coordinates) billet triangles on each row centre.
  auto& spans = scratch.spans;
  spans.resize(static_cast<std::size_t>(H));
  for (auto& sp : spans) sp.clear();
  for (std::size_t t = 0; t + 2 < billet_end; t += 3) {
    P q[3];
    if (!win(idx[t], q[0]) || !win(idx[t + 1], q[1]) || !win(idx[t + 2], q[2])) continue;
    const double area = (q[1].x - q[0].x) * (q[2].y - q[0].y) - (q[2].x - q[0].x) * (q[1].y - q[0].y);
    if (!(area < 0.0)) continue;  // culled (or degenerate)
    const double ylo = std::min({q[0].y, q[1].y, q[2].y});
    const double yhi = std::max({q[0].y, q[1].y, q[2].y});
    const int r0 = std::max(0, static_cast<int>(std::ceil(ylo - 0.5)));
    const int r1 = std::min(H - 1, static_cast<int>(std::floor(yhi - 0.5)));
    // Each edge in a canonical order (by y, then x), so the two triangles of a shared edge get
    // the same x on every row.
    struct Edge {
      double ax, ay, by, slope;
    } edges[3];
    int ne = 0;
    for (int e = 0; e < 3; ++e) {
      P a = q[e], b = q[(e + 1) % 3];
      if (a.y > b.y || (a.y == b.y && a.x > b.x)) std::swap(a, b);
      if (a.y == b.y) continue;
      edges[ne++] = {a.x, a.y, b.y, (b.x - a.x) / (b.y - a.y)};
    }
    for (int r = r0; r <= r1; ++r) {
      const double yc = r + 0.5;
      double lo = kInf, hi = -kInf;
      int crossings = 0;
      for (int e = 0; e < ne; ++e) {
        const Edge& g = edges[e];
        if (!(g.ay <= yc && yc <= g.by)) continue;
        const double x = g.ax + (yc - g.ay) * g.slope;
        lo = std::min(lo, x);
        hi = std::max(hi, x);
        ++crossings;
      }
      if (crossings >= 2 && hi > lo) spans[static_cast<std::size_t>(r)].push_back({lo, hi});
    }
  }
  // Per row, the merged run of spans that contains the most pixels: [ceil(L + 0.5), floor(R - 1.5)]
  // keeps a pixel's margin on either side of the pixel centres.
  std::vector<int>& L = scratch.L;
  std::vector<int>& R = scratch.R;
  L.assign(static_cast<std::size_t>(H), 1);
  R.assign(static_cast<std::size_t>(H), 0);
  for (int r = 0; r < H; ++r) {
    auto& sp = spans[static_cast<std::size_t>(r)];
    if (sp.empty()) continue;
    std::sort(sp.begin(), sp.end());
    double best = 0.0, cl = sp[0].first, cr = sp[0].second;
    auto close = [&] {
      if (cr - cl > best) {
        best = cr - cl;
        L[static_cast<std::size_t>(r)] = static_cast<int>(std::ceil(cl + 0.5));
        R[static_cast<std::size_t>(r)] = static_cast<int>(std::floor(cr - 1.5));
      }
    };
    for (std::size_t j = 1; j < sp.size(); ++j) {
      if (sp[j].first <= cr) {
        cr = std::max(cr, sp[j].second);
      } else {
        close();
        cl = sp[j].first;
        cr = sp[j].second;
      }
    }
    close();
  }
  // The largest run of rows with a common column range at least an eighth of the image wide.
  const int min_w = W / 8;
  PixelRect best;
  for (int r = 0; r < H;) {
    int x0 = L[static_cast<std::size_t>(r)], x1 = R[static_cast<std::size_t>(r)];
    if (x1 - x0 < min_w) {
      ++r;
      continue;
    }
    int e = r + 1;
    while (e < H && std::max(x0, L[static_cast<std::size_t>(e)]) + min_w <= std::min(x1, R[static_cast<std::size_t>(e)])) {
      x0 = std::max(x0, L[static_cast<std::size_t>(e)]);
      x1 = std::min(x1, R[static_cast<std::size_t>(e)]);
      ++e;
    }
    if (static_cast<long>(e - r) * (x1 - x0) > static_cast<long>(best.y1 - best.y0) * (best.x1 - best.x0))
      best = {std::max(x0, 0), r, std::min(x1 + 1, W), e};
    r = e;
  }
  if (best.empty()) return {};
  // Depth: over a rectangle, the billet's farthest point (its front-facing triangles) against the
  // nearest point of any roller or floor triangle, each triangle clipped to the rectangle grown by
  // a pixel in window coordinates, where 1 / w is affine.
  auto& poly = scratch.poly;
  auto& next = scratch.next;
  // Smallest (far) or largest (near) 1 / w of triangles [t0, t1) over `r`; NaN when a triangle
  // that counts has a vertex at or before the near plane.
  auto extreme = [&](const PixelRect& r, std::size_t t0, std::size_t t1, bool billet) {
    const double cx0 = r.x0 - 1.0, cx1 = r.x1 + 1.0, cy0 = r.y0 - 1.0, cy1 = r.y1 + 1.0;
    double e = billet ? kInf : 0.0;
    for (std::size_t t = t0; t + 2 < t1; t += 3) {
      P q[3];
      if (!win(idx[t], q[0]) || !win(idx[t + 1], q[1]) || !win(idx[t + 2], q[2])) {
        if (billet) continue;  // not among the covering triangles
        return std::numeric_limits<double>::quiet_NaN();
      }
      if (billet) {
        const double area = (q[1].x - q[0].x) * (q[2].y - q[0].y) - (q[2].x - q[0].x) * (q[1].y - q[0].y);
        if (!(area < 0.0)) continue;
      }
      if (std::max({q[0].x, q[1].x, q[2].x}) < cx0 || std::min({q[0].x, q[1].x, q[2].x}) > cx1 ||
          std::max({q[0].y, q[1].y, q[2].y}) < cy0 || std::min({q[0].y, q[1].y, q[2].y}) > cy1)
        continue;
      poly.clear();
      for (const P& v : q) poly.push_back({v.x, v.y, 1.0 / v.w});
      for (int side = 0; side < 4 && !poly.empty(); ++side) {
        const int axis = side / 2;
        const double lim = side == 0 ? cx0 : side == 1 ? cx1 : side == 2 ? cy0 : cy1;
        auto inside = [&](const std::array<double, 3>& a) { return side % 2 == 0 ? a[axis] >= lim : a[axis] <= lim; };
        next.clear();
        for (std::size_t j = 0; j < poly.size(); ++j) {
          const auto& a = poly[j];
          const auto& b = poly[(j + 1) % poly.size()];
          const bool ia = inside(a), ib = inside(b);
          if (ia) next.push_back(a);
          if (ia != ib) {
            const double f = (lim - a[axis]) / (b[axis] - a[axis]);
            next.push_back({a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])});
          }
        }
        poly.swap(next);
      }
      for (const auto& a : poly) e = billet ? std::min(e, a[2]) : std::max(e, a[2]);
    }
    return e;
  };
  // The billet in front: its farthest w (1 / smallest 1 / w) nearer than the others' nearest.
  auto hides = [&](const PixelRect& r) {
    const double billet_inv = extreme(r, 0, billet_end, true);
    const double others_inv = extreme(r, billet_end, others_end, false);
    if (!(billet_inv > 0.0) || !std::isfinite(billet_inv) || !(others_inv >= 0.0)) return false;
    return 1.0 / others_inv > (1.0 / billet_inv) * 1.001 + 1e-4;
  };
  if (hides(best)) return best;
  // Else the widest run of 32-pixel column strips where it holds (a billet seen partly from the
  // side is deeper there than the rollers beside it).
  constexpr int kStrip = 32;
  PixelRect run;
  int x0 = -1;
  for (int x = best.x0; x < best.x1; x += kStrip) {
    const int xe = std::min(best.x1, x + kStrip);
    const bool ok = hides({x, best.y0, xe, best.y1});
    if (ok && x0 < 0) x0 = x;
    if (x0 >= 0 && (!ok || xe == best.x1)) {
      const int end = ok ? xe : x;
      if (end - x0 > run.x1 - run.x0) run = {x0, best.y0, end, best.y1};
      x0 = -1;
    }
  }
  if (run.x1 - run.x0 < 2 * kStrip) return {};
  return run;
}

// ---- the 3D camera's error model (CPU) -------------------------------------------------------

struct DepthModelParams {
  std::uint64_t key = 0;
  const detail::GaussianTable* gauss = nullptr;
  std::uint32_t drop_below = 0, outlier_from = 0, wet_below = 0, fly_below = 0;
  float outlier_min = 0.0f, outlier_span = 0.0f, qk = 0.0f, sk = 0.0f, wet_factor = 1.0f;
  float inv_scale = 1.0f, jump = 0.0f;
  float nearf = 0.0f, zmin = 0.0f, zmax = 0.0f;  ///< linearization: z = near / d within [zmin, zmax]
  bool flying = false;
  std::uint8_t flag_mask = 0;
  int width = 0, height = 0;
  const float* rq = nullptr;  ///< rq[k] = 1 / (qk k) for 0 < k < rq_size (the quantization levels)
  int rq_size = 0;
  float* ideal = nullptr;     ///< written: the linearized depth buffer
  const std::uint8_t* flags = nullptr;
  const float* dbuf = nullptr;
  std::uint16_t* z16 = nullptr;
  std::uint8_t* effects = nullptr;   ///< or null
  float* truth_depth = nullptr;      ///< or null
  DepthSurface* truth_surface = nullptr;
};

/// Reversed depth d to metres: z = near / d; no surface (d = 0) and out-of-range depths become NaN.
/// The vector and scalar paths give the same bits for every d.
inline void linearizeRow(const float* __restrict d, float* __restrict z, int n, float nearf, float zmin,
                         float zmax) {
  const float nanf = std::numeric_limits<float>::quiet_NaN();
  int i = 0;
#if defined(__SSE2__)
  const __m128 vnear = _mm_set1_ps(nearf);
  const __m128 vmin = _mm_set1_ps(zmin);
  const __m128 vmax = _mm_set1_ps(zmax);
  const __m128 vnan = _mm_set1_ps(nanf);
  for (; i + 4 <= n; i += 4) {
    const __m128 x = _mm_div_ps(vnear, _mm_loadu_ps(d + i));  // d = 0 gives +inf: out of range
    const __m128 ok = _mm_and_ps(_mm_cmpge_ps(x, vmin), _mm_cmple_ps(x, vmax));
    _mm_storeu_ps(z + i, _mm_or_ps(_mm_and_ps(ok, x), _mm_andnot_ps(ok, vnan)));
  }
#endif
  for (; i < n; ++i) {
    const float x = d[i] > 0.0f ? nearf / d[i] : nanf;
    z[i] = (x >= zmin && x <= zmax) ? x : nanf;
  }
}

/// One pixel of the error model, every effect, in DepthCameraConfig's documented order: the
/// reference the common path below must match bit for bit. zu, zd: the rows above and below or null.
inline void depthModelPixel(const DepthModelParams& p, const float* zr, const float* zu, const float* zd,
                            int u, std::size_t i) {
  const float z0 = zr[u];
  if (!(z0 == z0)) {  // NaN: nothing in range
    p.z16[i] = 0;
    if (p.effects) p.effects[i] = 0;
    return;
  }
  const int W = p.width;
  const float qk = p.qk, sk = p.sk;
  const std::uint8_t f = p.flags[i] & p.flag_mask;
  const std::uint64_t h = detail::hashAt(p.key, i);
  std::uint8_t eff = 0;
  float z = z0;
  std::uint16_t result = 0;
  do {
    if (p.flying) {
      float lo = z0;
      float hi = z0;
      // NaN neighbours fail both comparisons and are ignored.
      auto take = [&](float zj) {
        lo = zj < lo ? zj : lo;
        hi = zj > hi ? zj : hi;
      };
      if (u > 0) take(zr[u - 1]);
      if (u + 1 < W) take(zr[u + 1]);
      if (zu) take(zu[u]);
      if (zd) take(zd[u]);
      if (hi - lo > p.jump) {
        const std::uint64_t b = detail::mix64(h ^ 0xA0761D6478BD642Full);
        if ((b & 0xFFFFu) < p.fly_below) {
          z = lo + static_cast<float>((b >> 16) & 0xFFFFu) * (1.0f / 65536.0f) * (hi - lo);
          eff |= kDepthFlying;
        }
      }
    }
    if (f & 8u) {
      eff = kDepthGrazingDropout;
      break;
    }
    if (f & 16u) {
      eff = kDepthShadowDropout;
      break;
    }
    const bool wet = (f & 32u) != 0;
    if (sk > 0.0f) {
      float sigma = sk * z * z;
      if (wet) sigma *= p.wet_factor;
      z += sigma * (*p.gauss)(static_cast<std::uint32_t>(h));
    }
    const std::uint32_t sel = static_cast<std::uint32_t>((h >> 32) & 0xFFFFFFu);
    if (sel < p.drop_below) {
      eff |= kDepthDropout;
      break;
    }
    if (wet) {
      eff |= kDepthWet;
      const std::uint64_t b = detail::mix64(h ^ 0xE7037ED1A0B428DBull);
      if ((b & 0xFFFFu) < p.wet_below) {
        eff |= kDepthWetDropout;
        break;
      }
    }
    if (sel >= p.outlier_from) {
      const std::uint64_t b = detail::mix64(h ^ 0x8EBC6AF09C88C6E3ull);
      z = p.outlier_min + static_cast<float>(b >> 48) * (1.0f / 65536.0f) * p.outlier_span;
      eff |= kDepthOutlier;
    }
    if (qk > 0.0f && z > 0.0f) {
      // Disparity 1 / z on a grid of qk = step / z_ref^2: the levels are z = 1 / (qk n), their
      // spacing step * (z / z_ref)^2.
      const float n = static_cast<float>(static_cast<std::int32_t>(1.0f / (qk * z) + 0.5f));
      z = n > 0.0f ? 1.0f / (qk * n) : z;
    }
    const float q = z * p.inv_scale + 0.5f;
    result = (q >= 1.0f && q < 65536.0f) ? static_cast<std::uint16_t>(q) : 0;
  } while (false);
  p.z16[i] = result;
  if (p.effects) p.effects[i] = eff;
}

/// One row of the error model: every pixel through the common path (a return with noise and
/// quantization, no effect), branch-light, marking the pixels where anything else may happen (no
/// return, a flag, a depth edge, a dropout or outlier draw, a quantization level outside the
/// table); those then go through depthModelPixel. Same bits as depthModelPixel on every pixel:
/// the same operations in the same order (the vector path lane by lane: IEEE single precision,
/// truncating conversions, no fused multiply-add), the second division a table of the same
/// quotients. g, odd: scratch of the row's width.
template <bool kFlying, bool kEffects>
void depthModelRow(const DepthModelParams& p, const float* __restrict zr, const float* zu, const float* zd,
                   std::size_t row, int* __restrict special, float* __restrict g,
                   std::uint8_t* __restrict odd) {
  const std::uint64_t key = p.key;
  const detail::GaussianTable& gauss = *p.gauss;
  const std::uint32_t drop_below = p.drop_below, outlier_from = p.outlier_from;
  const float qk = p.qk, sk = p.sk, inv_scale = p.inv_scale, jump = p.jump;
  const std::uint8_t flag_mask = p.flag_mask;
  const int W = p.width;
  const float* __restrict rq = p.rq;
  const int rq_size = p.rq_size;
  const std::uint8_t* __restrict flags = p.flags + row;
  std::uint16_t* __restrict z16 = p.z16 + row;
  std::uint8_t* __restrict effects = p.effects + (kEffects ? row : 0);
  // Neighbours that are missing are the pixel itself: neutral for the span.
  const float* __restrict up = zu ? zu : zr;
  const float* __restrict dn = zd ? zd : zr;
  // The per-pixel draws: selection (dropout, outlier) and the noise's Gaussian.
  for (int u = 1; u + 1 < W; ++u) {
    std::uint64_t h = detail::hashAt(key, row + u);
#if defined(__GNUC__)
    asm volatile("" : "+r"(h));  // keeps this loop scalar: GCC's SSE2 64-bit multiplies are slower
#endif
    const std::uint32_t sel = static_cast<std::uint32_t>((h >> 32) & 0xFFFFFFu);
    odd[u] = static_cast<std::uint8_t>(((flags[u] & flag_mask) != 0) | (sel < drop_below) | (sel >= outlier_from));
    g[u] = gauss(static_cast<std::uint32_t>(h));
  }
  int ns = 0;
  special[ns] = 0;  // the first and last columns: always through depthModelPixel
  ns += W > 0;
  int u = 1;
#if defined(__SSE2__)
  {
    const __m128 vsk = _mm_set1_ps(sk), vqk = _mm_set1_ps(qk), vone = _mm_set1_ps(1.0f),
                 vhalf = _mm_set1_ps(0.5f), vscale = _mm_set1_ps(inv_scale), vjump = _mm_set1_ps(jump),
                 vtop = _mm_set1_ps(65536.0f), vzero = _mm_setzero_ps();
    const __m128i vsize = _mm_set1_epi32(rq_size), vizero = _mm_setzero_si128(),
                  vbias = _mm_set1_epi32(32768), vflip = _mm_set1_epi16(static_cast<short>(0x8000));
    alignas(16) std::int32_t kk[4];
    for (; u + 5 <= W; u += 4) {
      const __m128 z0 = _mm_loadu_ps(zr + u);
      __m128 bad = _mm_cmpunord_ps(z0, z0);
      if (kFlying) {
        __m128 lo = z0, hi = z0;
        // take(zj): lo = zj < lo ? zj : lo (minps), hi = zj > hi ? zj : hi (maxps), in the same order.
        auto take = [&](const __m128 zj) {
          lo = _mm_min_ps(zj, lo);
          hi = _mm_max_ps(zj, hi);
        };
        take(_mm_loadu_ps(zr + u - 1));
        take(_mm_loadu_ps(zr + u + 1));
        take(_mm_loadu_ps(up + u));
        take(_mm_loadu_ps(dn + u));
        bad = _mm_or_ps(bad, _mm_cmpgt_ps(_mm_sub_ps(hi, lo), vjump));
      }
      __m128 z = z0;
      if (sk > 0.0f) z = _mm_add_ps(z, _mm_mul_ps(_mm_mul_ps(_mm_mul_ps(vsk, z), z), _mm_loadu_ps(g + u)));
      if (qk > 0.0f) {
        const __m128i k = _mm_cvttps_epi32(_mm_add_ps(_mm_div_ps(vone, _mm_mul_ps(vqk, z)), vhalf));
        const __m128i ok = _mm_and_si128(_mm_and_si128(_mm_cmpgt_epi32(k, vizero), _mm_cmplt_epi32(k, vsize)),
                                         _mm_castps_si128(_mm_cmpgt_ps(z, vzero)));
        bad = _mm_or_ps(bad, _mm_castsi128_ps(_mm_andnot_si128(ok, _mm_set1_epi32(-1))));
        _mm_store_si128(reinterpret_cast<__m128i*>(kk), _mm_and_si128(k, ok));
        const __m128 lev = _mm_setr_ps(rq[kk[0]], rq[kk[1]], rq[kk[2]], rq[kk[3]]);
        const __m128 okf = _mm_castsi128_ps(ok);
        z = _mm_or_ps(_mm_and_ps(okf, lev), _mm_andnot_ps(okf, z));
      }
      const __m128 q = _mm_add_ps(_mm_mul_ps(z, vscale), vhalf);
      const __m128i in = _mm_castps_si128(_mm_and_ps(_mm_cmpge_ps(q, vone), _mm_cmplt_ps(q, vtop)));
      const __m128i qi = _mm_and_si128(_mm_cvttps_epi32(q), in);
      // [0, 65535] to uint16 with SSE2's signed pack: offset, pack, flip the top bit back.
      const __m128i packed = _mm_xor_si128(_mm_packs_epi32(_mm_sub_epi32(qi, vbias), vizero), vflip);
      _mm_storel_epi64(reinterpret_cast<__m128i*>(z16 + u), packed);
      if (kEffects) std::memset(effects + u, 0, 4);
      std::uint32_t o4;  // odd[u .. u + 3], each 0 or 1
      std::memcpy(&o4, odd + u, 4);
      const int m = _mm_movemask_ps(bad) | static_cast<int>((o4 & 1u) | ((o4 >> 7) & 2u) | ((o4 >> 14) & 4u) |
                                                            ((o4 >> 21) & 8u));
      for (int l = 0; l < 4; ++l) {
        special[ns] = u + l;
        ns += (m >> l) & 1;
      }
    }
  }
#endif
  for (; u + 1 < W; ++u) {
    const float z0 = zr[u];
    bool bad = !(z0 == z0);
    if (kFlying) {
      float lo = z0;
      float hi = z0;
      auto take = [&](float zj) {
        lo = zj < lo ? zj : lo;
        hi = zj > hi ? zj : hi;
      };
      take(zr[u - 1]);
      take(zr[u + 1]);
      take(up[u]);
      take(dn[u]);
      bad = bad | (hi - lo > jump);
    }
    float z = z0;
    if (sk > 0.0f) {
      float sigma = sk * z * z;
      z += sigma * g[u];
    }
    if (qk > 0.0f) {
      const std::int32_t k = z > 0.0f ? static_cast<std::int32_t>(1.0f / (qk * z) + 0.5f) : 0;
      if (k > 0 && k < rq_size)
        z = rq[k];
      else
        bad = true;
    }
    const float q = z * inv_scale + 0.5f;
    z16[u] = (q >= 1.0f && q < 65536.0f) ? static_cast<std::uint16_t>(q) : 0;
    if (kEffects) effects[u] = 0;
    special[ns] = u;
    ns += bad | (odd[u] != 0);
  }
  // The first and last columns, and the marked pixels: the full model.
  if (W > 1) special[ns++] = W - 1;
  for (int j = 0; j < ns; ++j) depthModelPixel(p, zr, zu, zd, special[j], row + special[j]);
}

/// Rows [r0, r1): linearization (this thread's rows into p.ideal, the neighbouring rows of the
/// other threads into halo rows of its own), the truth images, the error model.
void depthModelRows(const DepthModelParams p, int r0, int r1) {
  const int W = p.width, H = p.height;
  if (r0 >= r1 || W <= 0) return;
  std::vector<float> halo_up(static_cast<std::size_t>(W)), halo_dn(static_cast<std::size_t>(W));
  std::vector<int> special(static_cast<std::size_t>(W) + 1);
  std::vector<float> g(static_cast<std::size_t>(W));
  std::vector<std::uint8_t> odd(static_cast<std::size_t>(W));
  auto lin = [&](int v, float* dst) {
    linearizeRow(p.dbuf + static_cast<std::size_t>(v) * W, dst, W, p.nearf, p.zmin, p.zmax);
  };
  auto own = [&](int v) {
    const std::size_t row = static_cast<std::size_t>(v) * W;
    lin(v, p.ideal + row);
    if (p.truth_depth != nullptr) {
      for (std::size_t i = row; i < row + W; ++i) {
        p.truth_depth[i] = p.ideal[i];
        p.truth_surface[i] =
            p.dbuf[i] > 0.0f ? static_cast<DepthSurface>(p.flags[i] & 7u) : DepthSurface::kNone;
      }
    }
  };
  if (r0 > 0) lin(r0 - 1, halo_up.data());
  if (r1 < H) lin(r1, halo_dn.data());
  own(r0);
  for (int v = r0; v < r1; ++v) {
    if (v + 1 < r1) own(v + 1);
    const std::size_t row = static_cast<std::size_t>(v) * W;
    const float* zr = p.ideal + row;
    const float* zu = v == 0 ? nullptr : v == r0 ? halo_up.data() : zr - W;
    const float* zd = v + 1 == H ? nullptr : v + 1 == r1 ? halo_dn.data() : zr + W;
    if (p.flying) {
      if (p.effects) depthModelRow<true, true>(p, zr, zu, zd, row, special.data(), g.data(), odd.data());
      else depthModelRow<true, false>(p, zr, zu, zd, row, special.data(), g.data(), odd.data());
    } else {
      if (p.effects) depthModelRow<false, true>(p, zr, zu, zd, row, special.data(), g.data(), odd.data());
      else depthModelRow<false, false>(p, zr, zu, zd, row, special.data(), g.data(), odd.data());
    }
  }
}

/// Flaw centre lines in the image. `project(p_world, n_world, px)` is true when the point faces
/// the camera and lands inside the image.
template <typename Project>
void flawTruth(const SceneState& scene, const std::vector<BilletView>& views, double fx,
               const Eigen::Isometry3d& T_cw, Project&& project, std::vector<FlawTruthPx>& out) {
  out.clear();
  for (const BilletView& view : views) {
    const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
    for (const sim::FlawLine& f : b.flaws) {
      const double s = std::max(f.start_m, 0.0);
      const double e = std::min(f.start_m + f.length_m, b.geometry.length_m);
      const double a0 = std::max(s, view.lo);
      const double a1 = std::min(e, view.hi);
      if (!(a1 > a0)) continue;
      std::vector<double> samples;
      samples.push_back(a0);
      for (double a = (std::floor(a0 * 1000.0) + 1.0) / 1000.0; a < a1; a += 0.001) samples.push_back(a);
      samples.push_back(a1);
      const bool dashed = f.dash_period_m > 0.0 && f.dash_duty < 1.0;
      if (dashed) {
        const double P = f.dash_period_m;
        for (long k = static_cast<long>(std::floor((a0 - f.start_m) / P)) - 1;
             f.start_m + k * P <= a1; ++k) {
          for (const double edge : {f.start_m + k * P, f.start_m + (k + f.dash_duty) * P}) {
            if (edge > a0 && edge < a1) samples.push_back(edge);
          }
        }
        std::sort(samples.begin(), samples.end());
      }
      const double p = perimeterOf(b.geometry, f.face, f.across_m);
      FlawTruthPx t;
      t.billet_index = view.index;
      t.flaw_id = f.id;
      t.face = f.face;
      bool any = false;
      std::vector<Eigen::Vector2d> run;
      double width_px = 0.0;
      double mid_gap = kInf;
      const double mid = 0.5 * (a0 + a1);
      for (std::size_t i = 0; i < samples.size(); ++i) {
        const double a = samples[i];
        Eigen::Vector3d n;
        const Eigen::Vector3d pw = detail::billetPointWorld(b, p, a, &n);
        Eigen::Vector2d px;
        const bool visible = project(pw, n, px);
        bool phase_on = true;
        if (dashed) {
          const double ph = std::fmod(a - f.start_m, f.dash_period_m);
          // Boundary samples belong to both sides.
          phase_on = ph <= f.dash_duty * f.dash_period_m + 1e-9 || ph >= f.dash_period_m - 1e-9;
        }
        if (visible) {
          if (!any) t.along_begin_m = a;
          t.along_end_m = a;
          any = true;
          t.centre_px.push_back(px);
          if (std::abs(a - mid) < mid_gap) {
            mid_gap = std::abs(a - mid);
            const double z = (T_cw * pw).z();
            width_px = z > 0.0 ? f.width_m * fx / z : 0.0;
          }
        }
        if (visible && phase_on) {
          run.push_back(px);
        } else if (!run.empty()) {
          t.lit_px.push_back(std::move(run));
          run.clear();
        }
      }
      if (!run.empty()) t.lit_px.push_back(std::move(run));
      if (!any) continue;
      t.width_px = width_px;
      out.push_back(std::move(t));
    }
  }
}

}  // namespace

// ---- view validation --------------------------------------------------------------------------

std::string validateView(const SceneState& scene, const MtCameraConfig& camera) {
  const Frustum f = mtFrustum(camera);
  const auto views = billetViews(scene, camera.T_world_camera.inverse(), f, 0.0);
  if (views.empty()) return "T_world_camera: the camera sees no part of any billet";
  return "";
}

std::string validateView(const SceneState& scene, const DepthCameraConfig& camera) {
  const Frustum f = depthFrustum(camera);
  const auto views = billetViews(scene, camera.T_world_camera.inverse(), f, 0.0);
  if (views.empty()) return "T_world_camera: the camera sees no part of any billet";
  return "";
}

// ---- the renderer -----------------------------------------------------------------------------

struct Renderer::Impl {
  detail::GlBackend gl;
  std::string status;
  Mesh mesh;
  std::vector<GpuVertex> verts;
  std::vector<std::uint32_t> idx;
  std::vector<Eigen::Vector3d> proj_points;
  std::vector<Eigen::Vector3d> scratch_p;
  std::vector<Eigen::Vector3d> scratch_n;
  std::vector<double> scratch_u;
  std::vector<detail::ClutterItem> items;
  std::vector<detail::WetBlob> blobs;
  std::vector<float> fbuf;
  std::vector<std::uint8_t> flags;
  std::vector<float> ideal;
  std::vector<std::uint32_t> scratch_idx;
  BandScratch band_scratch;
  std::vector<float> rq;  ///< the depth quantization levels for rq_qk (DepthModelParams::rq)
  float rq_qk = 0.0f;

  Impl() { status = gl.error(); }

  /// Index ends of the billet, roller and floor triangles in `mesh` (in that order).
  std::array<std::size_t, 3> surface_end{};
  /// Decal triangles by kind, gathered then appended to `idx` kind by kind.
  std::array<std::vector<std::uint32_t>, 16> decal_idx;
  std::array<std::pair<std::size_t, std::size_t>, 16> decal_range{};

  void clearDecals() {
    for (auto& v : decal_idx) v.clear();
  }
  /// Appends the gathered decal triangles to `idx`, recording each kind's (first, count).
  void flushDecals() {
    for (std::size_t k = 0; k < decal_idx.size(); ++k) {
      decal_range[k] = {idx.size(), decal_idx[k].size()};
      idx.insert(idx.end(), decal_idx[k].begin(), decal_idx[k].end());
    }
  }

  /// Surfaces of everything in view into `mesh`.
  /// Billets at the scene's texture step (the same in every camera), strips facing away from
  /// `eyes` left out (an eye: the camera; for the 3D camera also the projector).
  void buildSurfaces(const SceneState& scene, const std::vector<BilletView>& views,
                     const Eigen::Isometry3d& T_wc, const Eigen::Isometry3d& T_cw, const Frustum& f,
                     int corner_segments, double extra, const Eigen::Vector3d* eye, int floor_cells) {
    mesh.clear();
    detail::BilletTessellation tess;
    tess.ring_step_m = scene.appearance.texture_mesh_step_m;
    tess.across_step_m = scene.appearance.texture_mesh_step_m;
    tess.corner_segments = corner_segments;
    for (const BilletView& v : views) {
      for (const auto& iv : v.intervals) {
        detail::appendBillet(scene.billets[static_cast<std::size_t>(v.index)],
                             static_cast<std::uint32_t>(v.index), iv.first, iv.second, tess, mesh, eye);
      }
    }
    surface_end[0] = mesh.indices.size();
    for (std::size_t i = 0; i < scene.rollers.size(); ++i) {
      if (rollerVisible(scene.rollers[i], T_cw, f, extra)) {
        detail::appendRoller(scene.rollers[i], static_cast<std::uint32_t>(i), kRollerSegments, mesh);
      }
    }
    surface_end[1] = mesh.indices.size();
    if (scene.floor.enabled) {
      double x0, x1, y0, y1;
      if (floorFootprint(scene.floor, T_wc, f, 0.05 + extra, x0, x1, y0, y1)) {
        detail::appendFloor(scene.floor, x0, x1, y0, y1, floor_cells, floor_cells, mesh);
      }
    }
    surface_end[2] = mesh.indices.size();
  }

  /// Mesh -> GPU vertices with `make(p, n, v)` for the camera-dependent fields.
  template <typename Make>
  void surfaceVertices(const SceneState& scene, Make&& make) {
    verts.clear();
    idx.clear();
    verts.reserve(mesh.vertices.size());
    std::vector<BilletSeeds> seeds;
    for (const BilletInstance& b : scene.billets) seeds.push_back(billetSeeds(b.geometry));
    for (const MeshVertex& m : mesh.vertices) {
      GpuVertex v{};
      make(m.p, m.n, v);
      v.surf[0] = static_cast<float>(m.surf.x());
      v.surf[1] = static_cast<float>(m.surf.y());
      v.ids[0] = m.kind;
      if (m.kind == detail::kMeshFloor) v.local[0] = detail::floorField(m.surf);
      if (m.kind == detail::kMeshBillet || m.kind == detail::kMeshBilletEnd) {
        const BilletSeeds& s = seeds[m.owner];
        const sim::BilletGeometry& g = scene.billets[m.owner].geometry;
        v.local[1] = detail::groundField(s.texture, m.surf);
        v.ids[1] = s.texture;
        v.params[0] = s.gdir[0];
        v.params[1] = s.gdir[1];
        v.params[2] = static_cast<float>(g.width_m);
        v.params[3] = static_cast<float>(g.corner_radius_m);
      }
      verts.push_back(v);
    }
    idx = mesh.indices;
  }

  /// Reorders the billet's triangles (idx [0, surface_end[0])): first those whose vertices all
  /// have their ground-patch field below the soft edge of the ground threshold `threshold`
  /// (TextureUniforms::tex0[2]), where the texture's ground weight is exactly 0 and the program
  /// without ground patches gives the same bits; returns where the others begin.
  std::size_t partitionPlainBillet(float threshold) {
    const float below = threshold - 0.03f - 1e-3f;
    std::vector<std::uint32_t>& tri = scratch_idx;
    tri.clear();
    std::size_t w = 0;
    for (std::size_t t = 0; t + 2 < surface_end[0]; t += 3) {
      const bool plain = verts[idx[t]].local[1] < below && verts[idx[t + 1]].local[1] < below &&
                         verts[idx[t + 2]].local[1] < below;
      if (plain) {
        idx[w] = idx[t];
        idx[w + 1] = idx[t + 1];
        idx[w + 2] = idx[t + 2];
        w += 3;
      } else {
        tri.insert(tri.end(), {idx[t], idx[t + 1], idx[t + 2]});
      }
    }
    std::copy(tri.begin(), tri.end(), idx.begin() + static_cast<std::ptrdiff_t>(w));
    return w;
  }

  /// Draws index range [first, first + count); when `around` and `hidden` is not empty, only
  /// around `hidden` (below, above, left and right of it, scissored).
  void drawAround(const PixelRect& hidden, bool around, std::size_t first, std::size_t count, int W, int H) {
    if (!around || hidden.empty()) {
      gl.drawRange(first, count);
      return;
    }
    glEnable(GL_SCISSOR_TEST);
    const PixelRect parts[4] = {{0, 0, W, hidden.y0},
                                {0, hidden.y1, W, H},
                                {0, hidden.y0, hidden.x0, hidden.y1},
                                {hidden.x1, hidden.y0, W, hidden.y1}};
    for (const PixelRect& r : parts) {
      if (r.empty()) continue;
      glScissor(r.x0, r.y0, r.x1 - r.x0, r.y1 - r.y0);
      gl.drawRange(first, count);
    }
    glDisable(GL_SCISSOR_TEST);
  }

  void renderMt(const SceneState& scene, const MtCameraConfig& cam, std::uint64_t seed, MtImage& out);
  void renderDepth(const SceneState& scene, const DepthCameraConfig& cam, std::uint64_t seed,
                   DepthCapture& out);
};

// ---- MT -------------------------------------------------------------------------------------

void Renderer::Impl::renderMt(const SceneState& scene, const MtCameraConfig& cam, std::uint64_t seed,
                              MtImage& out) {
  out.error.clear();
  out.flaws.clear();
  out.indications.clear();
  out.width = out.height = 0;
  // A reused image keeps its pixel buffers until the sensor pass overwrites every pixel (no
  // zero-fill each frame); every failure empties them.
  auto fail = [&out](std::string message) {
    out.error = std::move(message);
    out.mono8.clear();
    out.mono16.clear();
  };
  out.format = cam.format;
  out.bit_depth = cam.bit_depth;
  out.intrinsics = cam.intrinsics;
  out.k1 = cam.k1;
  out.k2 = cam.k2;
  out.T_world_camera = cam.T_world_camera;
  out.frame_seed = seed;
  {
    std::string problems = joinProblems(scene.validate(), cam.validate());
    if (problems.empty()) problems = validateView(scene, cam);
    if (!problems.empty()) {
      fail("invalid MT render input (" + cam.name + "): " + problems);
      return;
    }
  }
  if (!status.empty()) {
    fail(status);
    return;
  }
  const sim::CameraIntrinsics& k = cam.intrinsics;
  const int W = k.width;
  const int H = k.height;
  const Eigen::Isometry3d T_wc = cam.T_world_camera;
  const Eigen::Isometry3d T_cw = T_wc.inverse();
  StageClock clock("MT");
  const Frustum frustum = mtFrustum(cam);
  const std::vector<BilletView> views = billetViews(scene, T_cw, frustum, 0.0);

  MtMaker maker;
  maker.init(cam);
  auto make = [&](const Eigen::Vector3d& p, const Eigen::Vector3d& n, GpuVertex& v) { maker.make(p, n, v); };

  const Eigen::Vector3d eye = T_wc.translation();
  buildSurfaces(scene, views, T_wc, T_cw, frustum, 8, 0.0, &eye, 12);
  surfaceVertices(scene, make);
  const std::size_t surface_count = idx.size();
  clock.mark("surfaces");

  // Decals: flaw indications, corner glow, false indications, chalk.
  const SurfaceAppearance& app = scene.appearance;
  const std::uint64_t decal_key = detail::streamKey(seed, kStreamMtDecal);
  const Eigen::Vector3d cam_pos = T_wc.translation();
  auto footprint = [&](const BilletInstance& b, const Eigen::Vector2d& s) {
    const Eigen::Vector3d pw = detail::billetPointWorld(b, s.x(), s.y(), nullptr);
    return std::max((T_cw * pw).z(), cam.near_clip_m) / k.fx_px;
  };
  clearDecals();
  auto emit = [&](const BilletInstance& b, DecalSpec& d, std::uint64_t id) {
    d.noise_key = detail::seed32(detail::hashAt(decal_key, id));
    appendDecal(b, d, make, verts, decal_idx[d.kind], scratch_p, scratch_n, scratch_u);
  };
  for (const BilletView& view : views) {
    const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
    const sim::BilletGeometry& g = b.geometry;
    const MtSurface& mt = b.mt;
    const std::uint64_t billet_key = detail::streamKey(mt.seed, 0x6d74ull + view.index);
    for (std::size_t fi = 0; fi < b.flaws.size(); ++fi) {
      const sim::FlawLine& f = b.flaws[fi];
      const double s = std::max(f.start_m, 0.0);
      const double e = std::min(f.start_m + f.length_m, g.length_m);
      if (!(e > s) || !view.overlaps(s, e) || f.contrast <= 0.0) continue;
      DecalSpec d;
      d.kind = kDecalFlaw;
      const std::uint64_t id = detail::hashAt(billet_key, 0x100000000ull + static_cast<std::uint32_t>(f.id));
      d.seed = detail::seed32(id);
      d.origin = Eigen::Vector2d(perimeterOf(g, f.face, f.across_m), f.start_m);
      const double fp = footprint(b, d.origin);
      const double hw = 5.0 * f.width_m + 3.0 * fp;  // line and halo
      d.u0 = -hw;
      d.u1 = hw;
      d.v0 = std::max(s, view.lo) - f.start_m - 2.0 * fp;
      d.v1 = std::min(e, view.hi) - f.start_m + 2.0 * fp;
      d.step_u = 2.0 * hw;
      d.step_v = cam.mesh_step_m;
      d.params[0] = static_cast<float>(f.contrast);
      d.params[1] = static_cast<float>(f.width_m);
      d.params[2] = static_cast<float>(f.dash_duty < 1.0 ? f.dash_period_m : 0.0);
      d.params[3] = static_cast<float>(f.dash_duty);
      d.length = static_cast<float>(f.length_m);
      emit(b, d, id);
    }
    if (mt.corner_glow_enabled && mt.corner_glow_radiance > 0.0) {
      // The corners bounding faces B and A: -X corner (0), ridge (L), +X corner (2L); only those
      // whose arc turns towards the camera somewhere.
      for (int c = 0; c < 3; ++c) {
        bool facing = false;
        const double mid = std::clamp(0.5 * (view.lo + view.hi), 0.0, g.length_m);
        // A sharp corner (r = 0) is looked at from its two faces' sides.
        const double reach = std::max(g.corner_radius_m, 1e-6);
        for (const double t : {-1.0, 0.0, 1.0}) {
          Eigen::Vector3d n;
          const Eigen::Vector3d p = detail::billetPointWorld(b, c * g.width_m + t * reach, mid, &n);
          facing = facing || n.dot(cam_pos - p) > 0.0;
        }
        if (!facing) continue;
        DecalSpec d;
        d.kind = kDecalGlow;
        const std::uint64_t id = detail::hashAt(billet_key, 0x200000000ull + c);
        d.seed = detail::seed32(id);
        d.origin = Eigen::Vector2d(c * g.width_m, 0.0);
        const double hw = 3.0 * mt.corner_glow_width_m;
        d.u0 = -hw;
        d.u1 = hw;
        d.v0 = std::max(view.lo, 0.0);
        d.v1 = std::min(view.hi, g.length_m);
        d.step_u = 2.0 * hw;  // fine over the arcs only (appendDecal): llvmpipe pays per thin triangle
        d.step_v = cam.mesh_step_m;
        d.params[0] = static_cast<float>(mt.corner_glow_radiance);
        d.params[1] = static_cast<float>(mt.corner_glow_width_m);
        // The decal's u runs along -perimeter (perp of the along axis); the profile is symmetric.
        emit(b, d, id);
      }
    }
    items.clear();
    detail::generateIndications(b, view.lo - 0.03, view.hi + 0.03, items);
    for (const detail::ClutterItem& it : items) {
      const double reach = 0.5 * it.size_m + 0.002;
      if (!view.overlaps(it.centre.y() - reach, it.centre.y() + reach)) continue;
      DecalSpec d;
      d.seed = detail::seed32(it.id);
      const double fp = footprint(b, it.centre);
      if (it.kind == IndicationKind::kScratch) {
        d.kind = kDecalScratch;
        d.axis = Eigen::Vector2d(std::cos(it.angle_rad), std::sin(it.angle_rad));
        d.origin = it.centre - 0.5 * it.size_m * d.axis;
        const double hw = 2.0 * mt.scratch_width_m + 3.0 * fp;
        d.u0 = -hw;
        d.u1 = hw;
        d.v0 = 0.0;
        d.v1 = it.size_m;
        d.step_u = 2.0 * hw;
        d.step_v = std::max(cam.mesh_step_m, 1e-3);
        d.params[0] = static_cast<float>(it.radiance);
        d.params[1] = static_cast<float>(mt.scratch_width_m);
        d.length = static_cast<float>(it.size_m);
      } else {
        d.kind = it.kind == IndicationKind::kClump ? kDecalClump : kDecalSpeck;
        d.origin = it.centre;
        const double hw = (it.kind == IndicationKind::kClump ? 0.75 : 1.5) * it.size_m + 3.0 * fp;
        d.u0 = d.v0 = -hw;
        d.u1 = d.v1 = hw;
        d.step_u = d.step_v = 2.0 * hw;
        d.params[0] = static_cast<float>(it.radiance);
        d.params[1] = static_cast<float>(it.size_m);
      }
      emit(b, d, it.id);
    }
    for (std::size_t ci = 0; ci < b.chalk.size(); ++ci) {
      const std::uint64_t base = detail::hashAt(billet_key, 0x300000000ull + ci);
      const double fp = k.fx_px > 0.0 ? (T_cw * detail::billetAxisWorld(b, view.lo)).z() / k.fx_px : 1e-4;
      chalkDecals(b, b.chalk[ci], base, static_cast<float>(app.chalk_uv_radiance), std::abs(fp),
                  cam.mesh_step_m, view, [&](DecalSpec& d, std::uint64_t id) { emit(b, d, id); });
    }
  }

  flushDecals();
  clock.mark("decals");
  if (std::getenv("BILLETMARK_RENDER_PROFILE") != nullptr) {
    for (const BilletView& v : views) std::fprintf(stderr, "MT view billet %d: along [%.3f, %.3f] in %zu intervals\n", v.index, v.lo, v.hi, v.intervals.size());
    std::fprintf(stderr, "MT %zu vertices, %zu surface triangles, %zu decal triangles\n", verts.size(), surface_count / 3, (idx.size() - surface_count) / 3);
  }
  // Draw.
  if (!gl.makeCurrent() || !gl.ensureMtTarget(W, H)) {
    fail(gl.error());
    return;
  }
  const TextureUniforms tu = textureUniforms(app, mtMillimetresPerPixel(cam, cam.uv_aim_distance_m) * 1e-3);
  const std::size_t plain_end = partitionPlainBillet(tu.tex0[2]);
  gl.upload(verts, idx);
  glBindFramebuffer(GL_FRAMEBUFFER, gl.mt.fbo);
  glViewport(0, 0, W, H);
  const GLfloat clear_e[4] = {kUncovered, 0.0f, 0.0f, 0.0f};
  const GLfloat clear_depth = 0.0f;
  glClearBufferfv(GL_COLOR, 0, clear_e);
  glClearBufferfv(GL_DEPTH, 0, &clear_depth);
  glEnable(GL_DEPTH_TEST);
  glDepthMask(GL_TRUE);
  glDepthFunc(GL_GREATER);
  glEnable(GL_CULL_FACE);
  glCullFace(GL_BACK);
  glFrontFace(GL_CW);  // image rows run along window y: the handedness flips
  glDisable(GL_BLEND);
  glDisable(GL_COLOR_LOGIC_OP);

  const double read_var = cam.read_noise_enabled ? cam.read_noise_e * cam.read_noise_e : 0.0;
  const float radiance[3] = {static_cast<float>(app.steel_uv_radiance), static_cast<float>(app.roller_uv_radiance),
                             static_cast<float>(app.floor_uv_radiance)};
  // BILLETMARK_NO_BAND: draw the rollers and the floor everywhere (for comparisons).
  const PixelRect hidden = std::getenv("BILLETMARK_NO_BAND") != nullptr
                               ? PixelRect{}
                               : billetHidesBand(verts, idx, surface_end[0], surface_end[2], W, H, cam.near_clip_m, band_scratch);
  if (clock.on())
    std::fprintf(stderr, "MT hidden band x [%d, %d) y [%d, %d), %zu of %zu billet triangles without ground\n",
                 hidden.x0, hidden.x1, hidden.y0, hidden.y1, plain_end / 3, surface_end[0] / 3);
  // The billet without ground patches (program 3), the rest of it, the rollers, the floor.
  const int kinds[4] = {3, 0, 1, 2};
  const std::size_t ends[4] = {plain_end, surface_end[0], surface_end[1], surface_end[2]};
  std::size_t first = 0;
  for (int part = 0; part < 4; ++part) {
    const int sk = kinds[part] == 3 ? 0 : kinds[part];
    const GLuint p = gl.mt_surface[kinds[part]];
    const std::size_t count = ends[part] - first;
    if (count == 0) continue;
    glUseProgram(p);
    glUniform1i(gl.uniform(p, "u_from_projector"), 0);
    glUniform4fv(gl.uniform(p, "u_tex0"), 1, tu.tex0);
    glUniform4fv(gl.uniform(p, "u_tex1"), 1, tu.tex1);
    glUniform1f(gl.uniform(p, "u_radiance"), radiance[sk]);
    glUniform1f(gl.uniform(p, "u_uv_texture_gain"), static_cast<float>(app.uv_texture_gain));
    drawAround(hidden, sk != 0, first, count, W, H);
    first = ends[part];
  }
  if (clock.on()) {
    glFinish();
    clock.mark("draw-surf");
  }

  if (idx.size() > surface_count && !std::getenv("NODECALS")) {
    // Per-billet variations would need per-billet draws; the first billet in view sets them.
    const MtSurface& mt0 = scene.billets[static_cast<std::size_t>(views.front().index)].mt;
    glDepthMask(GL_FALSE);
    glDepthFunc(GL_GEQUAL);
    glEnable(GL_BLEND);
    glBlendEquation(GL_FUNC_ADD);
    glBlendFunc(GL_ONE, GL_ONE);
    for (std::uint32_t kind = kDecalFlaw; kind <= kDecalChalk; ++kind) {
      const auto [from, count] = decal_range[kind];
      if (count == 0) continue;
      const GLuint p = gl.mt_decal[kind];
      glUseProgram(p);
      glUniform1i(gl.uniform(p, "u_from_projector"), 0);
      glUniform4f(gl.uniform(p, "u_var"), static_cast<float>(mt0.flaw_brightness_variation),
                  static_cast<float>(mt0.flaw_width_variation), static_cast<float>(mt0.corner_glow_variation),
                  0.0f);
      gl.drawRange(from, count);
    }
    glDisable(GL_BLEND);
    glDepthMask(GL_TRUE);
  }

  if (clock.on()) {
    glFinish();
    clock.mark("draw");
  }
  const std::size_t n = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  fbuf.resize(n);
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glReadPixels(0, 0, W, H, GL_RED, GL_FLOAT, fbuf.data());
  clock.mark("readback");
  if (glGetError() != GL_NO_ERROR) {
    fail("OpenGL: error while rendering the MT frame");
    return;
  }

  // Sensor: shot and read noise on the whole signal, saturation, gain, black level,
  // quantization (mt_sensor.cpp).
  detail::MtSensorParams sp;
  const int max_dn = (1 << cam.bit_depth) - 1;
  sp.full_well_e = static_cast<float>(cam.full_well_e);
  sp.dn_per_e = static_cast<float>(max_dn / cam.full_well_e * std::pow(10.0, cam.gain_db / 20.0));
  sp.black_dn = static_cast<float>(cam.black_level_dn) + 0.5f;
  sp.max_dn = static_cast<float>(max_dn);
  sp.shot = cam.shot_noise_enabled ? 1.0f : 0.0f;
  sp.read_var_e2 = static_cast<float>(read_var);
  sp.uncovered_below = 0.5f * kUncovered;
  sp.noise_key = detail::seed32(detail::streamKey(seed, kStreamMtSurface));
  out.width = W;
  out.height = H;
  const bool mono8 = cam.format == PixelFormat::kMono8;
  if (mono8) {
    out.mono16.clear();
    out.mono8.resize(n);
  } else {
    out.mono8.clear();
    out.mono16.resize(n);
  }
  parallelFor(H, 2, [&](int r0, int r1) {
    const std::size_t b = static_cast<std::size_t>(r0) * W;
    const std::size_t e = static_cast<std::size_t>(r1) * W;
    if (mono8) {
      detail::mtSensorToMono8(fbuf.data(), out.mono8.data(), b, e - b, sp);
    } else {
      detail::mtSensorToMono16(fbuf.data(), out.mono16.data(), b, e - b, sp);
    }
  });
  clock.mark("sensor");
  // Truth.
  auto project = [&](const Eigen::Vector3d& pw, const Eigen::Vector3d& nw, Eigen::Vector2d& px) {
    if (nw.dot(cam_pos - pw) <= 0.0) return false;
    if (!projectMt(cam, T_cw * pw, px)) return false;
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= W - 0.5 && px.y() <= H - 0.5;
  };
  flawTruth(scene, views, k.fx_px, T_cw, project, out.flaws);
  for (const BilletView& view : views) {
    const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
    items.clear();
    detail::generateIndications(b, view.lo, view.hi, items);
    for (const detail::ClutterItem& it : items) {
      Eigen::Vector3d nrm;
      const Eigen::Vector3d pw = detail::billetPointWorld(b, it.centre.x(), it.centre.y(), &nrm);
      IndicationTruthPx t;
      if (!project(pw, nrm, t.centre_px)) continue;
      t.kind = it.kind;
      t.billet_index = view.index;
      t.face = it.face;
      t.surface_m = it.centre;
      t.size_m = it.size_m;
      if (it.kind == IndicationKind::kScratch) {
        const Eigen::Vector2d axis(std::cos(it.angle_rad), std::sin(it.angle_rad));
        for (const double sgn : {-0.5, 0.5}) {
          const Eigen::Vector2d s = it.centre + sgn * it.size_m * axis;
          Eigen::Vector2d px;
          if (projectMt(cam, T_cw * detail::billetPointWorld(b, s.x(), s.y(), nullptr), px)) {
            t.polyline_px.push_back(px);
          }
        }
      }
      out.indications.push_back(std::move(t));
    }
  }
  clock.mark("truth");
}

// ---- 3D ---------------------------------------------------------------------------------------

void Renderer::Impl::renderDepth(const SceneState& scene, const DepthCameraConfig& cam,
                                 std::uint64_t seed, DepthCapture& out) {
  out.error.clear();
  out.flaws.clear();
  out.depth_z16.clear();
  out.intensity.clear();
  out.ideal_depth_m.clear();
  out.surface.clear();
  out.effects.clear();
  out.intrinsics = cam.intrinsics;
  out.depth_scale_m = cam.depth_scale_m;
  out.T_world_camera = cam.T_world_camera;
  out.frame_seed = seed;
  {
    std::string problems = joinProblems(scene.validate(), cam.validate());
    if (problems.empty()) problems = validateView(scene, cam);
    if (!problems.empty()) {
      out.error = "invalid 3D render input (" + cam.name + "): " + problems;
      return;
    }
  }
  if (!status.empty()) {
    out.error = status;
    return;
  }
  const sim::CameraIntrinsics& k = cam.intrinsics;
  const int W = k.width;
  const int H = k.height;
  const Eigen::Isometry3d T_wc = cam.T_world_camera;
  const Eigen::Isometry3d T_cw = T_wc.inverse();
  const Frustum frustum = depthFrustum(cam);
  // Occluders outside the camera's view can shadow what it sees: cull with the baseline added.
  const double extra = cam.projector_offset_cam_m.norm();
  const std::vector<BilletView> views = billetViews(scene, T_cw, frustum, extra);
  StageClock clock("3D");

  DepthMaker maker;
  maker.init(cam);
  proj_points.clear();
  auto make = [&](const Eigen::Vector3d& p, const Eigen::Vector3d& n, GpuVertex& v) {
    proj_points.push_back(maker.make(p, n, v));
  };
  // No strip culling here: the projector's depth pass draws the back faces.
  buildSurfaces(scene, views, T_wc, T_cw, frustum, 6, extra, nullptr, 16);
  surfaceVertices(scene, make);
  const std::size_t surface_count = idx.size();
  const std::size_t surface_vertices = verts.size();
  clock.mark("surfaces");

  const SurfaceAppearance& app = scene.appearance;
  const std::uint64_t decal_key = detail::streamKey(seed, kStreamDepthDecal);
  const double fp_nominal = cam.noise_reference_depth_m / k.fx_px;
  // Cracks (multiplicative), wet patches (flag + multiplicative), chalk (over).
  clearDecals();
  for (const BilletView& view : views) {
    const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
    const sim::BilletGeometry& g = b.geometry;
    const std::uint64_t billet_key = detail::streamKey(b.mt.seed, 0x6d74ull + view.index);
    if (app.crack_darkening <= 0.0) break;
    for (const sim::FlawLine& f : b.flaws) {
      const double s = std::max(f.start_m, 0.0);
      const double e = std::min(f.start_m + f.length_m, g.length_m);
      if (!(e > s) || !view.overlaps(s, e)) continue;
      DecalSpec d;
      d.kind = kDecalCrack;
      const std::uint64_t id = detail::hashAt(billet_key, 0x100000000ull + static_cast<std::uint32_t>(f.id));
      d.seed = detail::seed32(id);
      d.origin = Eigen::Vector2d(perimeterOf(g, f.face, f.across_m), f.start_m);
      const double hw = 2.0 * app.crack_width_m + 3.0 * fp_nominal;
      d.u0 = -hw;
      d.u1 = hw;
      d.v0 = std::max(s, view.lo) - f.start_m - 2.0 * fp_nominal;
      d.v1 = std::min(e, view.hi) - f.start_m + 2.0 * fp_nominal;
      d.step_u = 2.0 * hw;
      d.step_v = cam.mesh_step_m;
      d.params[0] = static_cast<float>(app.crack_darkening);
      d.params[1] = static_cast<float>(app.crack_width_m);
      d.length = static_cast<float>(f.length_m);
      appendDecal(b, d, make, verts, decal_idx[kDecalCrack], scratch_p, scratch_n, scratch_u);
    }
  }
  if (cam.wet_patches_enabled) {
    for (const BilletView& view : views) {
      const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
      blobs.clear();
      detail::generateWetPatches(b, view.lo - 0.05, view.hi + 0.05, blobs);
      for (const detail::WetBlob& w : blobs) {
        const double reach = 1.25 * w.radius_m;
        if (!view.overlaps(w.centre.y() - reach, w.centre.y() + reach)) continue;
        DecalSpec d;
        d.kind = kDecalWet;
        d.seed = detail::seed32(w.id);
        d.origin = w.centre;
        d.u0 = d.v0 = -reach;
        d.u1 = d.v1 = reach;
        d.step_u = d.step_v = std::max(cam.mesh_step_m, 0.5 * reach);
        d.params[0] = static_cast<float>(app.wet_darkening);
        d.params[1] = static_cast<float>(w.radius_m);
        appendDecal(b, d, make, verts, decal_idx[kDecalWet], scratch_p, scratch_n, scratch_u);
      }
    }
  }
  for (const BilletView& view : views) {
    const BilletInstance& b = scene.billets[static_cast<std::size_t>(view.index)];
    const std::uint64_t billet_key = detail::streamKey(b.mt.seed, 0x6d74ull + view.index);
    for (std::size_t ci = 0; ci < b.chalk.size(); ++ci) {
      const std::uint64_t base = detail::hashAt(billet_key, 0x300000000ull + ci);
      chalkDecals(b, b.chalk[ci], base, static_cast<float>(app.chalk_albedo), fp_nominal, cam.mesh_step_m,
                  view, [&](DecalSpec& d, std::uint64_t id) {
                    d.noise_key = detail::seed32(detail::hashAt(decal_key, id));
                    appendDecal(b, d, make, verts, decal_idx[kDecalChalk], scratch_p, scratch_n, scratch_u);
                  });
    }
  }
  flushDecals();

  // The projector's pinhole: same axes as the camera, shifted by the baseline, its field fitted
  // to what the camera can see: the image's border rays between the nearest and farthest depth
  // drawn (along a ray the projector coordinate moves monotonically, so this bounds every visible
  // point).
  {
    double zlo = kInf;
    double zhi = 0.0;
    for (std::size_t i = 0; i < surface_vertices; ++i) {  // geometry only: decals change nothing
      const GpuVertex& v = verts[i];
      if (v.clip[3] > kDepthNearM) {
        zlo = std::min(zlo, static_cast<double>(v.clip[3]));
        zhi = std::max(zhi, static_cast<double>(v.clip[3]));
      }
    }
    zlo = std::max(zlo, kDepthNearM);
    zhi = std::min(std::max(zhi, zlo), 4.0 * cam.max_range_m);
    double x0 = kInf, x1 = -kInf, y0 = kInf, y1 = -kInf;
    const int n_edge = 16;
    const Eigen::Vector3d& b = cam.projector_offset_cam_m;
    auto take = [&](double u, double v) {
      for (const double z : {zlo, zhi}) {
        const Eigen::Vector3d d = sim::pointFromDepth(k, u, v, z) - b;
        if (d.z() <= kDepthNearM) continue;
        x0 = std::min(x0, d.x() / d.z());
        x1 = std::max(x1, d.x() / d.z());
        y0 = std::min(y0, d.y() / d.z());
        y1 = std::max(y1, d.y() / d.z());
      }
    };
    for (int i = 0; i <= n_edge; ++i) {
      const double u = -0.5 + W * static_cast<double>(i) / n_edge;
      const double v = -0.5 + H * static_cast<double>(i) / n_edge;
      take(u, -0.5);
      take(u, H - 0.5);
      take(-0.5, v);
      take(W - 0.5, v);
    }
    if (!(x1 > x0) || !(y1 > y0)) {
      x0 = frustum.xl;
      x1 = frustum.xr;
      y0 = frustum.yt;
      y1 = frustum.yb;
    }
    const double mx = 0.03 * (x1 - x0);
    const double my = 0.03 * (y1 - y0);
    x0 -= mx;
    x1 += mx;
    y0 -= my;
    y1 += my;
    maker.pfx = cam.shadow_map_width / (x1 - x0);
    maker.pfy = cam.shadow_map_height / (y1 - y0);
    maker.pcx = -0.5 - x0 * maker.pfx;
    maker.pcy = -0.5 - y0 * maker.pfy;
    for (std::size_t i = 0; i < verts.size(); ++i) maker.projectorClip(proj_points[i], verts[i]);
  }

  clock.mark("decals");
  if (!gl.makeCurrent() || !gl.ensureShadowTarget(cam.shadow_map_width, cam.shadow_map_height) ||
      !gl.ensureDepthTarget(W, H)) {
    out.error = gl.error();
    return;
  }
  const TextureUniforms tu = textureUniforms(app, fp_nominal);
  const std::size_t plain_end = partitionPlainBillet(tu.tex0[2]);
  gl.upload(verts, idx);
  const GLfloat clear_depth = 0.0f;
  glDisable(GL_BLEND);
  glDisable(GL_COLOR_LOGIC_OP);
  glEnable(GL_DEPTH_TEST);
  glDepthMask(GL_TRUE);
  glDepthFunc(GL_GREATER);
  glEnable(GL_CULL_FACE);
  glFrontFace(GL_CW);

  // 1. Projector depth: back faces only (closed solids), so lit surfaces never shadow themselves.
  glBindFramebuffer(GL_FRAMEBUFFER, gl.shadow.fbo);
  glViewport(0, 0, cam.shadow_map_width, cam.shadow_map_height);
  glClearBufferfv(GL_DEPTH, 0, &clear_depth);
  glCullFace(GL_FRONT);
  glUseProgram(gl.d3_shadow);
  glUniform1i(gl.uniform(gl.d3_shadow, "u_from_projector"), 1);
  gl.drawRange(0, surface_count);
  glCullFace(GL_BACK);
  if (clock.on()) {
    glFinish();
    clock.mark("shadow");
  }

  // 2. Camera: intensity, flags, depth.
  glBindFramebuffer(GL_FRAMEBUFFER, gl.d3.fbo);
  glViewport(0, 0, W, H);
  const GLfloat zero4[4] = {0.0f, 0.0f, 0.0f, 0.0f};
  const GLuint zero4u[4] = {0u, 0u, 0u, 0u};
  glClearBufferfv(GL_COLOR, 0, zero4);
  glClearBufferuiv(GL_COLOR, 1, zero4u);
  glClearBufferfv(GL_DEPTH, 0, &clear_depth);
  glActiveTexture(GL_TEXTURE0);
  glBindTexture(GL_TEXTURE_2D, gl.shadow.depth);
  const float gain = static_cast<float>(cam.intensity_gain * 255.0);
  auto common = [&](GLuint p) {
    glUseProgram(p);
    glUniform1i(gl.uniform(p, "u_from_projector"), 0);
    glUniform4fv(gl.uniform(p, "u_tex0"), 1, tu.tex0);
    glUniform4fv(gl.uniform(p, "u_tex1"), 1, tu.tex1);
    glUniform1i(gl.uniform(p, "u_shadow"), 0);
    glUniform1f(gl.uniform(p, "u_pnear"), static_cast<float>(kDepthNearM));
    glUniform1f(gl.uniform(p, "u_bias"), static_cast<float>(cam.shadow_bias_m));
    glUniform1f(gl.uniform(p, "u_ambient"), static_cast<float>(cam.ambient));
    glUniform1f(gl.uniform(p, "u_gain"), gain);
    glUniform1f(gl.uniform(p, "u_noise_dn"),
                cam.intensity_noise_enabled ? static_cast<float>(cam.intensity_noise_dn) : 0.0f);
    glUniform1ui(gl.uniform(p, "u_noise_key"), detail::seed32(detail::streamKey(seed, kStreamDepthIntensity)));
  };
  const float albedo[3] = {static_cast<float>(app.steel_albedo), static_cast<float>(app.roller_albedo),
                           static_cast<float>(app.floor_albedo)};
  // The billet without ground patches (program 3), the rest of it, the rollers, the floor.
  const int kinds[4] = {3, 0, 1, 2};
  const std::size_t ends[4] = {plain_end, surface_end[0], surface_end[1], surface_end[2]};
  // BILLETMARK_NO_BAND: draw the rollers and the floor everywhere (for comparisons).
  const PixelRect hidden = std::getenv("BILLETMARK_NO_BAND") != nullptr
                               ? PixelRect{}
                               : billetHidesBand(verts, idx, surface_end[0], surface_end[2], W, H, kDepthNearM,
                                                 band_scratch);
  if (clock.on())
    std::fprintf(stderr, "3D hidden band x [%d, %d) y [%d, %d), %zu of %zu billet triangles without ground\n",
                 hidden.x0, hidden.x1, hidden.y0, hidden.y1, plain_end / 3, surface_end[0] / 3);
  std::size_t first = 0;
  for (int part = 0; part < 4; ++part) {
    const int sk = kinds[part] == 3 ? 0 : kinds[part];
    const GLuint p = gl.d3_surface[kinds[part]];
    if (ends[part] == first) continue;
    common(p);
    glUniform1f(gl.uniform(p, "u_albedo"), albedo[sk]);
    glUniform1f(gl.uniform(p, "u_cos_grazing"), static_cast<float>(std::cos(cam.grazing_angle_rad)));
    drawAround(hidden, sk != 0, first, ends[part] - first, W, H);
    first = ends[part];
  }

  const auto crack = decal_range[kDecalCrack];
  const auto wetr = decal_range[kDecalWet];
  const auto chalk = decal_range[kDecalChalk];
  if (crack.second + wetr.second + chalk.second > 0) {
    glDepthMask(GL_FALSE);
    glDepthFunc(GL_GEQUAL);
    glColorMaski(1, GL_FALSE, GL_FALSE, GL_FALSE, GL_FALSE);
    glEnable(GL_BLEND);
    glBlendEquation(GL_FUNC_ADD);
    glBlendFunc(GL_DST_COLOR, GL_ZERO);  // multiply
    if (crack.second > 0) {
      common(gl.d3_decal[1]);
      gl.drawRange(crack.first, crack.second);
    }
    if (wetr.second > 0) {
      common(gl.d3_decal[3]);
      gl.drawRange(wetr.first, wetr.second);
    }
    if (chalk.second > 0) {
      glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
      common(gl.d3_decal[0]);
      gl.drawRange(chalk.first, chalk.second);
    }
    glDisable(GL_BLEND);
    if (wetr.second > 0) {
      // Wet flag: OR into the flags, intensity untouched.
      glColorMaski(0, GL_FALSE, GL_FALSE, GL_FALSE, GL_FALSE);
      glColorMaski(1, GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
      glEnable(GL_COLOR_LOGIC_OP);
      glLogicOp(GL_OR);
      common(gl.d3_decal[2]);
      gl.drawRange(wetr.first, wetr.second);
      glDisable(GL_COLOR_LOGIC_OP);
    }
    glColorMaski(0, GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
    glColorMaski(1, GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
    glDepthMask(GL_TRUE);
    glDepthFunc(GL_GREATER);
  }

  if (clock.on()) {
    glFinish();
    clock.mark("draw");
  }
  const std::size_t n = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  fbuf.resize(n);
  flags.resize(n);
  out.intensity.resize(n);
  glReadPixels(0, 0, W, H, GL_DEPTH_COMPONENT, GL_FLOAT, fbuf.data());
  glReadBuffer(GL_COLOR_ATTACHMENT1);
  glReadPixels(0, 0, W, H, GL_RED_INTEGER, GL_UNSIGNED_BYTE, flags.data());
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glReadPixels(0, 0, W, H, GL_RED, GL_UNSIGNED_BYTE, out.intensity.data());
  if (glGetError() != GL_NO_ERROR) {
    out.error = "OpenGL: error while rendering the 3D frame";
    out.intensity.clear();
    return;
  }

  clock.mark("readback");
  // Error model (CPU): linearize, then the effects in the documented order.
  ideal.resize(n);
  out.depth_z16.resize(n);
  const bool truth = cam.keep_truth;
  if (truth) {
    out.ideal_depth_m.resize(n);
    out.surface.resize(n);
    out.effects.resize(n);
  }
  const float nearf = static_cast<float>(kDepthNearM);
  const float zmin = static_cast<float>(cam.min_range_m);
  const float zmax = static_cast<float>(cam.max_range_m);
  const int threads = cam.worker_threads;
  DepthModelParams mp;
  mp.key = detail::streamKey(seed, kStreamDepthModel);
  mp.gauss = &detail::GaussianTable::instance();
  const double zref = cam.noise_reference_depth_m;
  const double inv_zref2 = 1.0 / (zref * zref);
  // Selection draws (24 bits): dropout below, outlier from; disjoint, neither moves the other.
  mp.drop_below = cam.dropout_enabled ? static_cast<std::uint32_t>(cam.dropout_fraction * 16777216.0) : 0u;
  mp.outlier_from = cam.outliers_enabled && cam.outlier_fraction > 0.0
                        ? static_cast<std::uint32_t>((1.0 - cam.outlier_fraction) * 16777216.0)
                        : 0x2000000u;
  mp.wet_below = static_cast<std::uint32_t>(cam.wet_dropout_probability * 65536.0);
  mp.fly_below = static_cast<std::uint32_t>(cam.flying_probability * 65536.0);
  mp.outlier_min = static_cast<float>(cam.outlier_min_depth_m);
  mp.outlier_span = static_cast<float>(cam.outlier_max_depth_m - cam.outlier_min_depth_m);
  mp.qk = cam.quantization_enabled ? static_cast<float>(cam.quantization_step_m * inv_zref2) : 0.0f;
  mp.sk = cam.noise_enabled ? static_cast<float>(cam.noise_sigma_m * inv_zref2) : 0.0f;
  mp.wet_factor = static_cast<float>(cam.wet_noise_factor);
  mp.inv_scale = static_cast<float>(1.0 / cam.depth_scale_m);
  mp.flying = cam.flying_pixels_enabled;
  mp.jump = static_cast<float>(cam.flying_jump_threshold_m);
  mp.flag_mask = static_cast<std::uint8_t>((cam.grazing_dropout_enabled ? 8u : 0u) |
                                           (cam.shadow_dropout_enabled ? 16u : 0u) | 32u);
  mp.nearf = nearf;
  mp.zmin = zmin;
  mp.zmax = zmax;
  if (mp.qk > 0.0f) {
    // The quantization levels 1 / (qk k) for every k a depth down to half the nearest
    // return (noise, outliers) can round to; beyond, the division itself.
    const double zlow = 0.5 * std::min(cam.min_range_m, cam.outlier_min_depth_m);
    const int size = static_cast<int>(std::min(1.0 / (static_cast<double>(mp.qk) * zlow) + 2.0, 1048576.0));
    if (rq_qk != mp.qk || static_cast<int>(rq.size()) != size) {
      rq.resize(static_cast<std::size_t>(size));
      rq[0] = 0.0f;
      for (int k2 = 1; k2 < size; ++k2) rq[k2] = 1.0f / (mp.qk * static_cast<float>(k2));
      rq_qk = mp.qk;
    }
    mp.rq = rq.data();
    mp.rq_size = size;
  }
  mp.width = W;
  mp.height = H;
  mp.ideal = ideal.data();
  mp.flags = flags.data();
  mp.dbuf = fbuf.data();
  mp.z16 = out.depth_z16.data();
  mp.effects = truth ? out.effects.data() : nullptr;
  mp.truth_depth = truth ? out.ideal_depth_m.data() : nullptr;
  mp.truth_surface = truth ? out.surface.data() : nullptr;
  parallelFor(H, threads, [mp](int r0, int r1) { depthModelRows(mp, r0, r1); });
  clock.mark("model");
  const Eigen::Vector3d cam_pos = T_wc.translation();
  auto project = [&](const Eigen::Vector3d& pw, const Eigen::Vector3d& nw, Eigen::Vector2d& px) {
    if (nw.dot(cam_pos - pw) <= 0.0) return false;
    const Eigen::Vector3d pc = T_cw * pw;
    if (pc.z() <= 0.0) return false;
    px = Eigen::Vector2d(k.fx_px * pc.x() / pc.z() + k.cx_px, k.fy_px * pc.y() / pc.z() + k.cy_px);
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= W - 0.5 && px.y() <= H - 0.5;
  };
  std::vector<BilletView> strict = billetViews(scene, T_cw, frustum, 0.0);
  flawTruth(scene, strict, k.fx_px, T_cw, project, out.flaws);
  clock.mark("truth");
}

// ---- public -----------------------------------------------------------------------------------

Renderer::Renderer() : impl_(std::make_unique<Impl>()) {}
Renderer::~Renderer() = default;

const std::string& Renderer::status() const { return impl_->status; }
std::string Renderer::glDescription() const { return impl_->gl.description(); }

MtImage Renderer::render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed) {
  MtImage out;
  impl_->renderMt(scene, camera, frame_seed, out);
  return out;
}
void Renderer::render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed,
                      MtImage& out) {
  impl_->renderMt(scene, camera, frame_seed, out);
}
DepthCapture Renderer::render(const SceneState& scene, const DepthCameraConfig& camera,
                              std::uint64_t frame_seed) {
  DepthCapture out;
  impl_->renderDepth(scene, camera, frame_seed, out);
  return out;
}
void Renderer::render(const SceneState& scene, const DepthCameraConfig& camera, std::uint64_t frame_seed,
                      DepthCapture& out) {
  impl_->renderDepth(scene, camera, frame_seed, out);
}

Renderer& threadRenderer() {
  thread_local Renderer r;
  return r;
}

MtImage render(const SceneState& scene, const MtCameraConfig& camera, std::uint64_t frame_seed) {
  return threadRenderer().render(scene, camera, frame_seed);
}
DepthCapture render(const SceneState& scene, const DepthCameraConfig& camera, std::uint64_t frame_seed) {
  return threadRenderer().render(scene, camera, frame_seed);
}

namespace detail {

const GaussianTable& GaussianTable::instance() {
  static const GaussianTable t;
  return t;
}

GaussianTable::GaussianTable() {
  // Acklam's rational approximation of the normal quantile (relative error < 1.2e-9).
  auto quantile = [](double p) {
    static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                               1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00};
    static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                               6.680131188771972e+01, -1.328068155288572e+01};
    static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                               -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00};
    static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                               3.754408661907416e+00};
    const double lo = 0.02425;
    if (p < lo) {
      const double q = std::sqrt(-2.0 * std::log(p));
      return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
             ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
    }
    if (p > 1.0 - lo) {
      const double q = std::sqrt(-2.0 * std::log(1.0 - p));
      return -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
             ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
    }
    const double q = p - 0.5;
    const double r = q * q;
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
           (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
  };
  for (int i = 0; i <= kSize; ++i) {
    table_[i] = static_cast<float>(quantile((i + 0.5) / (kSize + 1.0)));
  }
}

}  // namespace detail

}  // namespace billetmark::render
