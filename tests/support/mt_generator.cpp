#include "mt_generator.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <random>

namespace billetmark::testing {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Lattice value in [-1, 1].
double lattice(long ix, long iy, std::uint64_t seed) {
  const std::uint64_t h = splitmix(seed ^ splitmix(static_cast<std::uint64_t>(ix) * 0x632BE59BD9B4E019ull ^
                                                   splitmix(static_cast<std::uint64_t>(iy))));
  return (static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0)) * 2.0 - 1.0;
}

double valueNoise(double x, double y, std::uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const long ix = static_cast<long>(fx), iy = static_cast<long>(fy);
  double tx = x - fx, ty = y - fy;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  const double a = lattice(ix, iy, seed), b = lattice(ix + 1, iy, seed);
  const double c = lattice(ix, iy + 1, seed), d = lattice(ix + 1, iy + 1, seed);
  return (a * (1 - tx) + b * tx) * (1 - ty) + (c * (1 - tx) + d * tx) * ty;
}

/// Box of width w (centred at 0) blurred by a Gaussian of sigma s, at offset d: 0..1.
double blurredBox(double d, double w, double s) {
  const double k = 1.0 / (std::sqrt(2.0) * s);
  return 0.5 * (std::erf((d + 0.5 * w) * k) - std::erf((d - 0.5 * w) * k));
}

/// Fast Gaussian noise: a fixed table of normal deviates indexed by a xorshift stream.
struct NoiseTable {
  std::vector<float> values;
  NoiseTable() : values(1 << 16) {
    std::mt19937_64 rng(12345);
    std::normal_distribution<double> n(0.0, 1.0);
    for (float& v : values) v = static_cast<float>(n(rng));
  }
};
const NoiseTable& noiseTable() {
  static const NoiseTable t;
  return t;
}

struct Clutter {
  enum Kind { kScratch, kClump, kSpeck } kind;
  double x_mm, along_mm;       // centre
  double length_mm, angle_rad; // scratch
  double width_mm;
  double rx_mm, ry_mm;         // clump/speck radii
  double contrast_sigma;
};

std::vector<Clutter> makeClutter(const MtStreamConfig& c) {
  std::mt19937_64 rng(splitmix(c.seed ^ 0xC1u));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<Clutter> out;
  const double W = c.face_width_mm, L = c.billet_length_mm;
  for (int i = 0; i < c.clutter.scratches; ++i) {
    Clutter k{};
    k.kind = Clutter::kScratch;
    k.x_mm = 5 + u(rng) * (W - 10);
    k.along_mm = u(rng) * L;
    k.length_mm = 3 + u(rng) * 27;  // short: 3-30 mm
    k.angle_rad = (u(rng) * 2 - 1) * kPi / 2;  // any angle to travel
    k.width_mm = 0.3 + u(rng) * 0.5;
    k.contrast_sigma = 5 + u(rng) * 15;
    out.push_back(k);
  }
  for (int i = 0; i < c.clutter.clumps; ++i) {
    Clutter k{};
    k.kind = Clutter::kClump;
    k.x_mm = 5 + u(rng) * (W - 10);
    k.along_mm = u(rng) * L;
    k.rx_mm = 1.5 + u(rng) * 3.0;
    k.ry_mm = 1.5 + u(rng) * 4.0;
    k.contrast_sigma = 8 + u(rng) * 30;
    out.push_back(k);
  }
  for (int i = 0; i < c.clutter.specks; ++i) {
    Clutter k{};
    k.kind = Clutter::kSpeck;
    k.x_mm = u(rng) * W;
    k.along_mm = u(rng) * L;
    k.rx_mm = k.ry_mm = 0.2 + u(rng) * 0.4;
    k.contrast_sigma = 1000;  // saturates
    out.push_back(k);
  }
  return out;
}

}  // namespace

double faceTexture(double a, double l, std::uint64_t seed) {
  // Mill scale: two octaves of value noise; grinding marks: streaks at 25 deg to the axis.
  const double mill = 0.6 * valueNoise(a / 2.2, l / 2.2, seed) +
                      0.3 * valueNoise(a / 0.8, l / 0.8, seed ^ 0x51u);
  const double phi = 25.0 * kPi / 180.0;
  const double t = a * std::cos(phi) + l * std::sin(phi);
  const double streak = 0.25 * std::sin(2 * kPi * t / 1.3 + 3.0 * valueNoise(a / 6.0, l / 6.0, seed ^ 0x77u)) *
                        (0.5 + 0.5 * valueNoise(a / 4.0, l / 4.0, seed ^ 0x99u));
  return mill + streak;
}

int mtFrameCount(const MtStreamConfig& c) {
  int n = 0;
  while (c.first_row0_mm + n * c.step_mm < c.billet_length_mm) ++n;
  return n;
}

MtFrame generateMtFrame(const MtStreamConfig& c, int k) {
  MtFrame f;
  f.row0_mm = c.first_row0_mm + k * c.step_mm;
  f.encoder_count = static_cast<std::int64_t>(std::floor(f.row0_mm * c.counts_per_mm + 1e-9));
  const int W = c.width, H = c.height;
  const double mpp = c.mm_per_px;
  const double shot_k = c.shot_noise ? 0.1 : 0.0;  // variance per grey level
  const auto sigmaAt = [&](double level) { return std::sqrt(c.read_noise * c.read_noise + shot_k * std::max(0.0, level)); };

  // Separable slow illumination field over the billet and a frame-fixed vignetting.
  std::vector<double> col_x(W), col_illum(W), row_along(H), row_illum(H);
  for (int x = 0; x < W; ++x) {
    col_x[x] = (x - c.x_origin_px) * mpp;
    col_illum[x] = c.uneven_illumination ? 1.0 + 0.15 * std::cos(2 * kPi * col_x[x] / 260.0 + 0.7) : 1.0;
  }
  for (int r = 0; r < H; ++r) {
    row_along[r] = f.row0_mm + r * mpp;
    row_illum[r] = c.uneven_illumination ? 1.0 + 0.1 * std::sin(2 * kPi * row_along[r] / 700.0 + 1.3) : 1.0;
  }
  const double cxv = 0.5 * (W - 1), cyv = 0.5 * (H - 1), r2max = cxv * cxv + cyv * cyv;

  // Texture tile (0.1 mm per texel, 512 x 512, wrapped), computed once per seed.
  static thread_local std::uint64_t tile_seed = ~0ull;
  static thread_local std::vector<float> tile;
  if (tile_seed != c.seed) {
    tile.assign(512 * 512, 0.f);
    for (int j = 0; j < 512; ++j) {
      for (int i = 0; i < 512; ++i) {
        tile[static_cast<size_t>(j) * 512 + i] = static_cast<float>(faceTexture(i * 0.1, j * 0.1, c.seed));
      }
    }
    tile_seed = c.seed;
  }

  // Clean image (float), then features, then noise.
  cv::Mat clean(H, W, CV_32F);
  for (int r = 0; r < H; ++r) {
    float* row = clean.ptr<float>(r);
    const double along = row_along[r];
    const bool on_billet = along >= 0 && along <= c.billet_length_mm;
    const int tj = static_cast<int>(std::lround(along / 0.1)) & 511;
    for (int x = 0; x < W; ++x) {
      const double xm = col_x[x];
      const double dx = x - cxv, dy = r - cyv;
      const double vig = c.vignetting ? 1.0 - 0.3 * (dx * dx + dy * dy) / r2max : 1.0;
      const double illum = col_illum[x] * row_illum[r] * vig;
      double v;
      if (on_billet && xm >= 0 && xm <= c.face_width_mm) {
        const int ti = static_cast<int>(std::lround(xm / 0.1)) & 511;
        v = c.background + c.texture_amplitude * tile[static_cast<size_t>(tj) * 512 + ti];
        if (c.corner_glow) {
          const double d0 = xm, d1 = c.face_width_mm - xm;
          const double s2 = 2 * c.glow_sigma_mm * c.glow_sigma_mm;
          v += c.glow_amplitude * (std::exp(-d0 * d0 / s2) + std::exp(-d1 * d1 / s2));
        }
      } else {
        v = c.off_face;
        if (on_billet && c.corner_glow) {
          const double d = xm < 0 ? -xm : xm - c.face_width_mm;
          v += 0.5 * c.glow_amplitude * std::exp(-d * d / (2 * c.glow_sigma_mm * c.glow_sigma_mm));
        }
      }
      row[x] = static_cast<float>(v * illum);
    }
  }
  const double psf_mm = c.psf_sigma_px * mpp;
  const double top = f.row0_mm, bottom = f.row0_mm + (H - 1) * mpp;
  const auto illumAt = [&](int x, int r) {
    const double dx = x - cxv, dy = r - cyv;
    const double vig = c.vignetting ? 1.0 - 0.3 * (dx * dx + dy * dy) / r2max : 1.0;
    return col_illum[x] * row_illum[r] * vig;
  };
  // Flaws.
  for (const MtFlaw& fl : c.flaws) {
    const double end = std::min(fl.start_mm + fl.length_mm, c.billet_length_mm);
    if (end < top - 2 || fl.start_mm > bottom + 2) continue;
    const int r0 = std::max(0, static_cast<int>(std::floor((fl.start_mm - 1 - top) / mpp)));
    const int r1 = std::min(H - 1, static_cast<int>(std::ceil((end + 1 - top) / mpp)));
    for (int r = r0; r <= r1; ++r) {
      const double along = row_along[r];
      double lit = blurredBox(along - 0.5 * (fl.start_mm + end), end - fl.start_mm, psf_mm);
      if (fl.dash_period_mm > 0) {
        const double ph = std::fmod(along - fl.start_mm, fl.dash_period_mm);
        if (ph > fl.dash_duty * fl.dash_period_mm) lit = 0;
      }
      if (lit <= 1e-4) continue;
      const double xc = fl.x2d_mm + fl.slope * (along - fl.start_mm);
      const int x0 = std::max(0, static_cast<int>(std::floor(c.x_origin_px + (xc - fl.width_mm - 1) / mpp)));
      const int x1 = std::min(W - 1, static_cast<int>(std::ceil(c.x_origin_px + (xc + fl.width_mm + 1) / mpp)));
      float* row = clean.ptr<float>(r);
      for (int x = x0; x <= x1; ++x) {
        const double p = blurredBox(col_x[x] - xc, fl.width_mm, psf_mm);
        if (p <= 1e-4) continue;
        const double illum = illumAt(x, r);
        const double amp = fl.contrast_sigma * sigmaAt(c.background * illum);
        row[x] += static_cast<float>(lit * p * amp);
      }
    }
  }
  // Clutter.
  const std::vector<Clutter> clutter = makeClutter(c);
  const double sat = c.mono16 ? 4095.0 / 16.0 : 255.0;
  for (const Clutter& cl : clutter) {
    const double ext = cl.kind == Clutter::kScratch ? 0.5 * cl.length_mm + 1 : 3 * std::max(cl.rx_mm, cl.ry_mm);
    if (cl.along_mm + ext < top || cl.along_mm - ext > bottom) continue;
    const int r0 = std::max(0, static_cast<int>(std::floor((cl.along_mm - ext - top) / mpp)));
    const int r1 = std::min(H - 1, static_cast<int>(std::ceil((cl.along_mm + ext - top) / mpp)));
    const int x0 = std::max(0, static_cast<int>(std::floor(c.x_origin_px + (cl.x_mm - ext) / mpp)));
    const int x1 = std::min(W - 1, static_cast<int>(std::ceil(c.x_origin_px + (cl.x_mm + ext) / mpp)));
    for (int r = r0; r <= r1; ++r) {
      float* row = clean.ptr<float>(r);
      for (int x = x0; x <= x1; ++x) {
        const double dx = col_x[x] - cl.x_mm, dy = row_along[r] - cl.along_mm;
        double p = 0;
        if (cl.kind == Clutter::kScratch) {
          const double ca = std::cos(cl.angle_rad), sa = std::sin(cl.angle_rad);
          const double t = dx * sa + dy * ca;   // along the scratch
          const double n = dx * ca - dy * sa;   // across it
          p = blurredBox(n, cl.width_mm, psf_mm) * blurredBox(t, cl.length_mm, psf_mm);
        } else {
          const double q = dx * dx / (cl.rx_mm * cl.rx_mm) + dy * dy / (cl.ry_mm * cl.ry_mm);
          p = std::exp(-0.5 * q * q);  // flat-topped blob
        }
        if (p <= 1e-4) continue;
        if (cl.kind == Clutter::kSpeck) {
          row[x] = static_cast<float>(std::max<double>(row[x], p > 0.5 ? sat + 50 : row[x]));
        } else {
          row[x] += static_cast<float>(p * cl.contrast_sigma * sigmaAt(c.background));
        }
      }
    }
  }
  // Noise and quantization.
  const std::vector<float>& nt = noiseTable().values;
  std::uint64_t state = splitmix(c.seed * 7919ull + static_cast<std::uint64_t>(k) + 1);
  f.image.create(H, W, c.mono16 ? CV_16UC1 : CV_8UC1);
  const double scale = c.mono16 ? 16.0 : 1.0;
  const double maxv = c.mono16 ? 4095.0 : 255.0;
  for (int r = 0; r < H; ++r) {
    const float* in = clean.ptr<float>(r);
    for (int x = 0; x < W; ++x) {
      state ^= state << 13;
      state ^= state >> 7;
      state ^= state << 17;
      const double v = in[x];
      const double noisy = (v + sigmaAt(v) * nt[state & 0xFFFF]) * scale;
      const double q = std::clamp(std::round(noisy), 0.0, maxv);
      if (c.mono16) {
        f.image.ptr<std::uint16_t>(r)[x] = static_cast<std::uint16_t>(q);
      } else {
        f.image.ptr<unsigned char>(r)[x] = static_cast<unsigned char>(q);
      }
    }
  }
  return f;
}

std::vector<MtFrame> generateMtStream(const MtStreamConfig& c) {
  std::vector<MtFrame> out;
  const int n = mtFrameCount(c);
  for (int k = 0; k < n; ++k) out.push_back(generateMtFrame(c, k));
  return out;
}

std::vector<MtFlaw> randomFlaws(int count, double L, double W, double min_contrast, std::uint64_t seed) {
  std::mt19937_64 rng(splitmix(seed ^ 0xF1u));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<MtFlaw> out;
  int attempts = 0;
  while (static_cast<int>(out.size()) < count && attempts++ < 10000) {
    MtFlaw f;
    f.length_mm = 50 + u(rng) * 450;
    if (f.length_mm > L - 40) continue;
    f.start_mm = 20 + u(rng) * (L - 40 - f.length_mm);
    f.x2d_mm = 10 + u(rng) * (W - 20);
    f.width_mm = 0.5 + u(rng) * 1.5;
    f.contrast_sigma = min_contrast + u(rng) * 6.0;
    f.slope = (u(rng) * 2 - 1) * std::tan(2.0 * kPi / 180.0);
    if (u(rng) < 0.3) {
      f.dash_period_mm = 6 + u(rng) * 10;
      f.dash_duty = 0.6 + u(rng) * 0.3;
    }
    bool clash = false;
    for (const MtFlaw& g : out) {
      const bool overlap = f.start_mm < g.start_mm + g.length_mm + 20 && g.start_mm < f.start_mm + f.length_mm + 20;
      const double fx_end = f.x2d_mm + f.slope * f.length_mm, gx_end = g.x2d_mm + g.slope * g.length_mm;
      if (overlap && (std::abs(f.x2d_mm - g.x2d_mm) < 10 || std::abs(fx_end - gx_end) < 10)) clash = true;
    }
    const double x_end = f.x2d_mm + f.slope * f.length_mm;
    if (x_end < 8 || x_end > W - 8) clash = true;
    if (!clash) out.push_back(f);
  }
  return out;
}

cv::Mat renderUvView(double sa, double sl, int cols, int rows, const UvViewConfig& c, std::uint64_t tseed) {
  cv::Mat img(rows, cols, CV_8UC1);
  std::mt19937_64 rng(splitmix(c.seed));
  std::normal_distribution<double> n(0.0, c.noise);
  const double psf = 0.08;
  for (int r = 0; r < rows; ++r) {
    for (int x = 0; x < cols; ++x) {
      const double a = sa + (x - 0.5 * (cols - 1)) * c.mm_per_px;
      const double l = sl + (r - 0.5 * (rows - 1)) * c.mm_per_px;
      double v = c.background + c.texture * faceTexture(a, l, tseed);
      const double along_lit = 0.5 * (1 + std::erf((l - sl) / (std::sqrt(2.0) * psf)));
      v += c.line * along_lit * blurredBox(a - sa, c.line_width_mm, psf);
      img.at<unsigned char>(r, x) = cv::saturate_cast<unsigned char>(v + n(rng));
    }
  }
  return img;
}

ObliqueView renderObliqueView(double sa, double sl, const ObliqueViewConfig& c, std::uint64_t tseed) {
  ObliqueView out;
  const double t = c.tilt_deg * kPi / 180.0;
  out.start_cam_m = Eigen::Vector3d(0.0, 0.0, c.camera_distance_m);
  const Eigen::Vector3d normal(-std::sin(t), 0.0, -std::cos(t));
  out.axis_across = Eigen::Vector3d(-std::cos(t), 0.0, std::sin(t));
  out.axis_along = Eigen::Vector3d(0.0, -1.0, 0.0);
  out.fx_px = c.fx_px;
  out.fy_px = c.fy_px;
  out.cx_px = 0.5 * (c.width - 1);
  out.cy_px = 0.5 * (c.height - 1);
  out.intensity.create(c.height, c.width, CV_8UC1);
  std::mt19937_64 rng(splitmix(c.seed));
  std::normal_distribution<double> n(0.0, c.noise);
  const double rot = c.rotation_deg * kPi / 180.0;
  const double cr = std::cos(rot), sr = std::sin(rot);
  const double psf = 0.15;
  for (int v = 0; v < c.height; ++v) {
    for (int u = 0; u < c.width; ++u) {
      const Eigen::Vector3d ray((u - out.cx_px) / c.fx_px, (v - out.cy_px) / c.fy_px, 1.0);
      // Plane through the start with `normal`: normal . (s ray - S) = 0.
      const double s = normal.dot(out.start_cam_m) / normal.dot(ray);
      const Eigen::Vector3d p = s * ray;
      const Eigen::Vector3d d = (p - out.start_cam_m) * 1e3;  // mm
      const double a3 = d.dot(out.axis_across), l3 = d.dot(out.axis_along);
      // Face coordinates of the 2D view (rotation and scale about the start).
      const double a2 = sa + c.scale * (cr * a3 - sr * l3);
      const double l2 = sl + c.scale * (sr * a3 + cr * l3);
      double val = c.base + c.texture * faceTexture(a2, l2, tseed);
      const double along_lit = 0.5 * (1 + std::erf((l2 - sl) / (std::sqrt(2.0) * psf)));
      val -= c.crack * along_lit * blurredBox(a2 - sa, c.crack_width_mm, psf);
      const double norm = std::clamp(val / 255.0, 0.0, 1.0);
      const double lit = 255.0 * c.gain * std::pow(norm, c.gamma) + c.offset;
      out.intensity.at<unsigned char>(v, u) = cv::saturate_cast<unsigned char>(lit + n(rng));
    }
  }
  return out;
}

}  // namespace billetmark::testing
