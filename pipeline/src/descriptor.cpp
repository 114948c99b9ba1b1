#include "pipeline/descriptor.hpp"

#include "pipeline/geometry.hpp"

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace billetmark::pipeline {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

int cellSamples(const DescriptorConfig& c) {
  return std::max(2, static_cast<int>(std::lround(c.cell_mm / c.sample_mm)));
}
int windowSamples(double half_mm, double pitch_mm) {
  return static_cast<int>(std::ceil(half_mm / pitch_mm - 1e-9));
}

/// The refinement's descriptor over the coarse patch (p samples a side): refine_grid cells of
/// p / refine_grid samples, the p' <= p samples they cover starting `offset` into the patch.
struct FineLayout {
  DescriptorConfig cfg;
  int offset = 0;
};
FineLayout fineLayout(const DescriptorConfig& c) {
  FineLayout f;
  f.cfg = c;
  const int p = c.grid * cellSamples(c);
  const int cs = p / c.refine_grid;
  f.cfg.grid = c.refine_grid;
  f.cfg.cell_mm = cs * c.sample_mm;
  f.offset = (p - c.refine_grid * cs) / 2;
  return f;
}

/// Per-sample channels of Eq. 2 with integral images, so any cell sum is four lookups.
struct Channels {
  int cols = 0, rows = 0;                 // of the grid
  std::vector<double> icos, isin, ivalid; // (cols + 1) x (rows + 1) integral images
  double at(const std::vector<double>& ii, int c0, int r0, int c1, int r1) const {
    const int w = cols + 1;
    return ii[r1 * w + c1] - ii[r0 * w + c1] - ii[r1 * w + c0] + ii[r0 * w + c0];
  }
};

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

/// The flaw's own band in a patch of p x p samples, patch-relative and half-open: columns
/// [x0, x1) from just before the start (row y0) to the patch's end. Empty when the mask is off.
struct Band {
  int x0 = 0, x1 = 0, y0 = 0;
};
Band flawBand(int p, const DescriptorConfig& cfg) {
  Band b;
  if (!(cfg.flaw_mask_half_width_mm > 0.0)) return b;
  const double mid = 0.5 * (p - 1);
  const double hw = cfg.flaw_mask_half_width_mm / cfg.sample_mm;
  b.x0 = std::max(0, static_cast<int>(std::floor(mid - hw + 0.5)));
  b.x1 = std::min(p, static_cast<int>(std::ceil(mid + hw + 0.5)));
  b.y0 = std::max(0, static_cast<int>(std::floor(mid - cfg.flaw_mask_before_mm / cfg.sample_mm + 0.5)));
  return b;
}

/// Samples [c0, c1) x [r0, r1) left out of the contrast normalisation's median and MAD.
struct StatsExclusion {
  int c0 = 0, r0 = 0, c1 = 0, r1 = 0;
};

/// The grid blurred by a Gaussian of smooth_mm (missing samples stay missing), so that the 2D
/// camera's fine pixels and the 3D camera's coarser ones describe the same scales.
FaceGrid smoothed(const FaceGrid& in_raw, const DescriptorConfig& cfg, const StatsExclusion& ex = {}) {
  // Robust contrast normalisation first: (value - median) / MAD, clipped. Gain, offset and most
  // of a gamma change drop out, and neither the UV particle line nor a specular spot can
  // outweigh the texture they sit on.
  FaceGrid in = in_raw;
  if (cfg.clip_sigma > 0.0) {
    std::vector<double> v;
    for (int r = 0; r < in.rows; ++r) {
      for (int c = 0; c < in.cols; ++c) {
        const float x = in.at(c, r);
        if (c >= ex.c0 && c < ex.c1 && r >= ex.r0 && r < ex.r1) continue;
        if (std::isfinite(x)) v.push_back(x);
      }
    }
    const double med = median(v);
    for (double& x : v) x = std::abs(x - med);
    const double mad = std::max(1e-6, 1.4826 * median(v));
    for (float& x : in.values) {
      if (std::isfinite(x)) x = static_cast<float>(std::clamp((x - med) / mad, -cfg.clip_sigma, cfg.clip_sigma));
    }
  }
  if (!(cfg.smooth_mm > 0.0)) return in;
  cv::Mat v(in.rows, in.cols, CV_32F), w(in.rows, in.cols, CV_32F);
  for (int r = 0; r < in.rows; ++r) {
    for (int c = 0; c < in.cols; ++c) {
      const float x = in.at(c, r);
      const bool ok = std::isfinite(x);
      v.at<float>(r, c) = ok ? x : 0.0f;
      w.at<float>(r, c) = ok ? 1.0f : 0.0f;
    }
  }
  const double sigma = cfg.smooth_mm / in.pitch_mm;
  cv::GaussianBlur(v, v, cv::Size(), sigma, sigma, cv::BORDER_REPLICATE);
  cv::GaussianBlur(w, w, cv::Size(), sigma, sigma, cv::BORDER_REPLICATE);
  FaceGrid out = in;
  for (int r = 0; r < in.rows; ++r) {
    for (int c = 0; c < in.cols; ++c) {
      if (!std::isfinite(in.at(c, r))) continue;
      out.values[static_cast<size_t>(r) * in.cols + c] = v.at<float>(r, c) / std::max(1e-6f, w.at<float>(r, c));
    }
  }
  return out;
}

Channels makeChannels(const FaceGrid& g_in, const DescriptorConfig& cfg, const StatsExclusion& ex = {}) {
  const FaceGrid g = smoothed(g_in, cfg, ex);
  Channels ch;
  ch.cols = g.cols;
  ch.rows = g.rows;
  const size_t n = static_cast<size_t>(g.cols) * g.rows;
  std::vector<double> mag(n, 0.0), ang(n, 0.0);
  std::vector<unsigned char> ok(n, 0);
  std::vector<double> mags;
  mags.reserve(n);
  for (int r = 1; r + 1 < g.rows; ++r) {
    for (int c = 1; c + 1 < g.cols; ++c) {
      const float l = g.at(c - 1, r), rr = g.at(c + 1, r), u = g.at(c, r - 1), d = g.at(c, r + 1);
      if (!std::isfinite(l) || !std::isfinite(rr) || !std::isfinite(u) || !std::isfinite(d)) {
        continue;
      }
      const double gx = 0.5 * (static_cast<double>(rr) - l);
      const double gy = 0.5 * (static_cast<double>(d) - u);
      const size_t i = static_cast<size_t>(r) * g.cols + c;
      mag[i] = std::hypot(gx, gy);
      ang[i] = std::atan2(gy, gx);
      ok[i] = 1;
      mags.push_back(mag[i]);
    }
  }
  const double med = cfg.compress_magnitude ? median(mags) : 0.0;
  const int w = g.cols + 1;
  ch.icos.assign(static_cast<size_t>(w) * (g.rows + 1), 0.0);
  ch.isin = ch.icos;
  ch.ivalid = ch.icos;
  for (int r = 0; r < g.rows; ++r) {
    double rc = 0.0, rs = 0.0, rv = 0.0;
    for (int c = 0; c < g.cols; ++c) {
      const size_t i = static_cast<size_t>(r) * g.cols + c;
      if (ok[i]) {
        double m = mag[i];
        if (cfg.compress_magnitude) m = med > 0.0 ? m / (m + med) : (m > 0.0 ? 1.0 : 0.0);
        rc += m * std::cos(cfg.harmonic_m * ang[i]);
        rs += m * std::sin(cfg.harmonic_m * ang[i]);
        rv += 1.0;
      }
      const size_t o = static_cast<size_t>(r + 1) * w + (c + 1);
      const size_t above = static_cast<size_t>(r) * w + (c + 1);
      ch.icos[o] = ch.icos[above] + rc;
      ch.isin[o] = ch.isin[above] + rs;
      ch.ivalid[o] = ch.ivalid[above] + rv;
    }
  }
  return ch;
}

/// D for the patch whose first sample is (c0, r0); false when it lacks samples or texture.
bool descriptorAt(const Channels& ch, int c0, int r0, const DescriptorConfig& cfg,
                  std::vector<float>& out, std::string* note) {
  const int cs = cellSamples(cfg);
  const int p = cfg.grid * cs;
  if (c0 < 0 || r0 < 0 || c0 + p > ch.cols || r0 + p > ch.rows) {
    if (note) *note = "patch leaves the sampled region";
    return false;
  }
  // The flaw's own band (from just before its start onward) is left out: under UV it is a
  // bright particle line, after cleaning a faint crack, so it would describe the two cameras
  // differently. The texture around it is the same in both.
  const Band band = flawBand(p, cfg);
  const int bx0 = band.x0, bx1 = band.x1, by0 = band.y0, by1 = band.x1 > band.x0 ? p : 0;
  const auto boxSum = [&](const std::vector<double>& ii, int x0, int y0, int x1, int y1) {
    double v = ch.at(ii, c0 + x0, r0 + y0, c0 + x1, r0 + y1);
    const int ix0 = std::max(x0, bx0), ix1 = std::min(x1, bx1);
    const int iy0 = std::max(y0, by0), iy1 = std::min(y1, by1);
    if (ix0 < ix1 && iy0 < iy1) v -= ch.at(ii, c0 + ix0, r0 + iy0, c0 + ix1, r0 + iy1);
    return v;
  };
  const double area = static_cast<double>(p) * p - static_cast<double>(bx1 - bx0) * (by1 - by0);
  const double valid = boxSum(ch.ivalid, 0, 0, p, p);
  if (valid < cfg.min_valid_fraction * area) {
    if (note) *note = "too few valid samples in the patch";
    return false;
  }
  out.resize(static_cast<size_t>(2 * cfg.grid * cfg.grid));
  double norm2 = 0.0;
  size_t k = 0;
  for (int b = 0; b < cfg.grid; ++b) {
    for (int a = 0; a < cfg.grid; ++a) {
      const int x0 = a * cs, y0 = b * cs;
      const double sc = boxSum(ch.icos, x0, y0, x0 + cs, y0 + cs);
      const double ss = boxSum(ch.isin, x0, y0, x0 + cs, y0 + cs);
      out[k++] = static_cast<float>(sc);
      out[k++] = static_cast<float>(ss);
      norm2 += sc * sc + ss * ss;
    }
  }
  if (!(norm2 > 1e-18)) {
    if (note) *note = "no texture in the patch";
    return false;
  }
  // Normalise, clip, renormalise (SIFT's answer to lighting and to a few dominant edges).
  const double inv = 1.0 / std::sqrt(norm2);
  double n2 = 0.0;
  for (float& v : out) {
    v = static_cast<float>(std::clamp(v * inv, -cfg.clip, cfg.clip));
    n2 += static_cast<double>(v) * v;
  }
  const double inv2 = 1.0 / std::sqrt(n2);
  for (float& v : out) v = static_cast<float>(v * inv2);
  return true;
}

double l2(const float* a, const float* b, size_t n) {
  double s = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(a[i]) - b[i];
    s += d * d;
  }
  return std::sqrt(s);
}

/// Index of the smallest finite value (the first of equals), -1 when there is none.
int argminFinite(const std::vector<double>& v) {
  int best = -1;
  for (int i = 0; i < static_cast<int>(v.size()); ++i) {
    if (std::isfinite(v[static_cast<size_t>(i)]) && (best < 0 || v[static_cast<size_t>(i)] < v[static_cast<size_t>(best)])) best = i;
  }
  return best;
}

/// Nearest position on a distance surface (its index `best`, argminFinite's), refined by
/// parabolas through the neighbours.
DescriptorMatch pickBest(const std::vector<double>& dist, int best, int wa, int wl, double pitch, double h1) {
  DescriptorMatch m;
  const int na = 2 * wa + 1, nl = 2 * wl + 1;
  m.candidates = 0;
  for (double d : dist) m.candidates += std::isfinite(d) ? 1 : 0;
  if (best < 0) {
    m.message = "no position of the search window could be described";
    return m;
  }
  const int bi = best % na, bj = best / na;
  m.distance = dist[static_cast<size_t>(best)];
  m.second_distance = std::numeric_limits<double>::infinity();
  for (int j = 0; j < nl; ++j) {
    for (int i = 0; i < na; ++i) {
      if (std::abs(i - bi) <= 2 && std::abs(j - bj) <= 2) continue;
      const double d = dist[static_cast<size_t>(j * na + i)];
      if (std::isfinite(d)) m.second_distance = std::min(m.second_distance, d);
    }
  }
  auto refine = [&](int i, int j, int di, int dj, int ni, int nj) {
    const int i0 = i - di, j0 = j - dj, i1 = i + di, j1 = j + dj;
    if (i0 < 0 || j0 < 0 || i1 >= ni || j1 >= nj) return 0.0;
    const double a = dist[static_cast<size_t>(j0 * na + i0)];
    const double b = dist[static_cast<size_t>(j * na + i)];
    const double c = dist[static_cast<size_t>(j1 * na + i1)];
    const double den = a - 2.0 * b + c;
    if (!std::isfinite(a) || !std::isfinite(c) || !(den > 1e-12)) return 0.0;
    return std::clamp(0.5 * (a - c) / den, -0.5, 0.5);
  };
  const double fa = refine(bi, bj, 1, 0, na, nl);
  const double fl = refine(bi, bj, 0, 1, na, nl);
  m.across_mm = (bi - wa + fa) * pitch;
  m.along_mm = (bj - wl + fl) * pitch;
  m.matched = m.distance <= h1;
  if (!m.matched) {
    std::ostringstream s;
    s << "best descriptor distance " << m.distance << " above h1 = " << h1;
    m.message = s.str();
  }
  return m;
}

cv::Mat toU8(const FaceGrid& g) {
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  for (float v : g.values) {
    if (std::isfinite(v)) {
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  cv::Mat out(g.rows, g.cols, CV_8UC1, cv::Scalar(0));
  if (!(hi > lo)) return out;
  const float s = 255.0f / (hi - lo);
  for (int r = 0; r < g.rows; ++r) {
    for (int c = 0; c < g.cols; ++c) {
      const float v = g.at(c, r);
      out.at<unsigned char>(r, c) =
          std::isfinite(v) ? cv::saturate_cast<unsigned char>((v - lo) * s) : 0;
    }
  }
  return out;
}

}  // namespace

std::string DescriptorConfig::validate() const {
  std::ostringstream s;
  if (grid < 1 || grid > 16) s << "descriptor.grid must be 1..16; ";
  if (harmonic_m < 1 || harmonic_m > 8) s << "descriptor.harmonic_m must be 1..8; ";
  if (!(sample_mm > 0.0)) s << "descriptor.sample_mm must be > 0; ";
  if (!(cell_mm >= 2.0 * sample_mm)) s << "descriptor.cell_mm must be >= 2 samples; ";
  if (!(clip > 0.0 && clip <= 1.0)) s << "descriptor.clip must be in (0, 1]; ";
  if (!(search_half_across_mm >= 0.0) || !(search_half_along_mm >= 0.0)) {
    s << "descriptor.search_half_*_mm must be >= 0; ";
  }
  if (!(h1 > 0.0)) s << "descriptor.h1 must be > 0; ";
  if (!(min_valid_fraction >= 0.0 && min_valid_fraction <= 1.0)) {
    s << "descriptor.min_valid_fraction must be in [0, 1]; ";
  }
  if (refine_grid < 0 || refine_grid > 32) s << "descriptor.refine_grid must be 0..32; ";
  if (refine_grid > 0 && sample_mm > 0.0 && cell_mm >= 2.0 * sample_mm && grid >= 1 &&
      grid * cellSamples(*this) < 2 * refine_grid) {
    s << "descriptor.refine_grid must leave its cells 2 samples at least (grid x cell_mm / sample_mm / 2 at most); ";
  }
  if (!(refine_half_mm >= 0.0 && refine_half_mm <= patchMm())) {
    s << "descriptor.refine_half_mm must be in [0, the patch's side (grid x cell_mm)]; ";
  }
  if (depth_radius_px < 0) s << "descriptor.depth_radius_px must be >= 0; ";
  if (min_depth_samples < 1) s << "descriptor.min_depth_samples must be >= 1; ";
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

double descriptorDistance(const Descriptor& a, const Descriptor& b) {
  if (a.values.empty() || a.values.size() != b.values.size() || a.grid != b.grid ||
      a.harmonic_m != b.harmonic_m) {
    return std::numeric_limits<double>::infinity();
  }
  return l2(a.values.data(), b.values.data(), a.values.size());
}

int patchSamples(const DescriptorConfig& c) { return c.grid * cellSamples(c) + 2; }
int searchSamplesAcross(const DescriptorConfig& c) {
  return 2 * windowSamples(c.search_half_across_mm, c.sample_mm) + patchSamples(c);
}
int searchSamplesAlong(const DescriptorConfig& c) {
  return 2 * windowSamples(c.search_half_along_mm, c.sample_mm) + patchSamples(c);
}

FaceGrid sampleImage(const cv::Mat& image, const FaceToImage& map, int cols, int rows,
                     double pitch_mm) {
  FaceGrid g;
  g.cols = cols;
  g.rows = rows;
  g.pitch_mm = pitch_mm;
  g.values.assign(static_cast<size_t>(cols) * rows, kNaN);
  if (image.empty() || image.channels() != 1 ||
      (image.depth() != CV_8U && image.depth() != CV_16U && image.depth() != CV_32F)) {
    return g;
  }
  // Footprint of one sample in pixels, covered by sub x sub nearest-pixel taps.
  const double scale = std::max({std::hypot(map.dcol_dacross, map.drow_dacross),
                                 std::hypot(map.dcol_dalong, map.drow_dalong)});
  const int sub = std::clamp(static_cast<int>(std::ceil(scale * pitch_mm)), 1, 16);
  const double cc = g.centreCol(), cr = g.centreRow();
  if (map.dcol_dalong == 0.0 && map.drow_dacross == 0.0) {
    // Axis-aligned (a 2D camera's frame): the taps' columns depend on the sample's column only
    // and their rows on its row; the same taps as below, computed once.
    std::vector<int> tap_col(static_cast<size_t>(cols) * sub), tap_row(static_cast<size_t>(rows) * sub);
    for (int c = 0; c < cols; ++c)
      for (int si = 0; si < sub; ++si) {
        const double a = (c - cc + (si + 0.5) / sub - 0.5) * pitch_mm;
        tap_col[static_cast<size_t>(c) * sub + si] = static_cast<int>(std::lround(map.col0 + map.dcol_dacross * a));
      }
    for (int r = 0; r < rows; ++r)
      for (int sj = 0; sj < sub; ++sj) {
        const double l = (r - cr + (sj + 0.5) / sub - 0.5) * pitch_mm;
        tap_row[static_cast<size_t>(r) * sub + sj] = static_cast<int>(std::lround(map.row0 + map.drow_dalong * l));
      }
    auto run = [&](auto tag) {
      using T = decltype(tag);
      for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
          double sum = 0.0;
          bool inside = true;
          for (int sj = 0; sj < sub && inside; ++sj) {
            const int py = tap_row[static_cast<size_t>(r) * sub + sj];
            if (py < 0 || py >= image.rows) {
              inside = false;
              break;
            }
            const T* row = image.ptr<T>(py);
            for (int si = 0; si < sub; ++si) {
              const int px = tap_col[static_cast<size_t>(c) * sub + si];
              if (px < 0 || px >= image.cols) {
                inside = false;
                break;
              }
              sum += row[px];
            }
          }
          if (inside) g.values[static_cast<size_t>(r) * cols + c] = static_cast<float>(sum / (sub * sub));
        }
      }
    };
    switch (image.depth()) {
      case CV_8U: run(static_cast<unsigned char>(0)); break;
      case CV_16U: run(static_cast<std::uint16_t>(0)); break;
      default: run(0.0f); break;
    }
    return g;
  }
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      double sum = 0.0;
      bool inside = true;
      for (int sj = 0; sj < sub && inside; ++sj) {
        for (int si = 0; si < sub; ++si) {
          const double a = (c - cc + (si + 0.5) / sub - 0.5) * pitch_mm;
          const double l = (r - cr + (sj + 0.5) / sub - 0.5) * pitch_mm;
          const int px = static_cast<int>(
              std::lround(map.col0 + map.dcol_dacross * a + map.dcol_dalong * l));
          const int py = static_cast<int>(
              std::lround(map.row0 + map.drow_dacross * a + map.drow_dalong * l));
          if (px < 0 || py < 0 || px >= image.cols || py >= image.rows) {
            inside = false;
            break;
          }
          switch (image.depth()) {
            case CV_8U: sum += image.at<unsigned char>(py, px); break;
            case CV_16U: sum += image.at<std::uint16_t>(py, px); break;
            default: sum += image.at<float>(py, px); break;
          }
        }
      }
      if (inside) {
        g.values[static_cast<size_t>(r) * cols + c] = static_cast<float>(sum / (sub * sub));
      }
    }
  }
  return g;
}

FaceGrid sampleOblique(const cv::Mat& intensity, const PinholeIntrinsics& k,
                       const FacePlaneView& view, int cols, int rows, double pitch_mm) {
  FaceGrid g;
  g.cols = cols;
  g.rows = rows;
  g.pitch_mm = pitch_mm;
  g.values.assign(static_cast<size_t>(cols) * rows, kNaN);
  if (intensity.empty() || intensity.channels() != 1 || !(k.fx_px > 0.0) || !(k.fy_px > 0.0)) {
    return g;
  }
  cv::Mat f;
  if (intensity.depth() == CV_32F) {
    f = intensity;
  } else {
    intensity.convertTo(f, CV_32F);
  }
  const double cc = g.centreCol(), cr = g.centreRow();
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      const Eigen::Vector3d p = view.pointAt((c - cc) * pitch_mm, (r - cr) * pitch_mm);
      if (!(p.z() > 0.0)) continue;
      const double u = k.fx_px * p.x() / p.z() + k.cx_px;
      const double v = k.fy_px * p.y() / p.z() + k.cy_px;
      const int u0 = static_cast<int>(std::floor(u)), v0 = static_cast<int>(std::floor(v));
      if (u0 < 0 || v0 < 0 || u0 + 1 >= f.cols || v0 + 1 >= f.rows) continue;
      const double fu = u - u0, fv = v - v0;
      const float* row0 = f.ptr<float>(v0);
      const float* row1 = f.ptr<float>(v0 + 1);
      const double val = (1 - fv) * ((1 - fu) * row0[u0] + fu * row0[u0 + 1]) +
                         fv * ((1 - fu) * row1[u0] + fu * row1[u0 + 1]);
      g.values[static_cast<size_t>(r) * cols + c] = static_cast<float>(val);
    }
  }
  return g;
}

std::optional<Descriptor> computeDescriptor(const FaceGrid& grid, const DescriptorConfig& cfg,
                                            std::string* note) {
  const std::string err = cfg.validate();
  if (!err.empty()) {
    if (note) *note = err;
    return std::nullopt;
  }
  if (grid.cols < 3 || grid.rows < 3) {
    if (note) *note = "patch too small";
    return std::nullopt;
  }
  const int p = cfg.grid * cellSamples(cfg);
  // The patch centred on the grid's centre (p samples starting (size - p) / 2).
  const int c0 = (grid.cols - p) / 2, r0 = (grid.rows - p) / 2;
  // The 2D patch's median and MAD without the flaw's band: under UV the band holds the bright
  // particle line and its halo, which would set the contrast of the texture around it.
  const Band band = flawBand(p, cfg);
  StatsExclusion ex;
  if (band.x1 > band.x0) ex = {c0 + band.x0, r0 + band.y0, c0 + band.x1, grid.rows};
  const Channels ch = makeChannels(grid, cfg, ex);
  Descriptor d;
  d.grid = cfg.grid;
  d.harmonic_m = cfg.harmonic_m;
  if (!descriptorAt(ch, c0, r0, cfg, d.values, note)) return std::nullopt;
  if (cfg.refine_grid > 0) {
    const FineLayout fl = fineLayout(cfg);
    // A patch that holds the coarse D holds the fine one; one that has no fine D (no texture
    // in some cell arrangement) is matched without the refinement.
    if (descriptorAt(ch, c0 + fl.offset, r0 + fl.offset, fl.cfg, d.fine, nullptr)) {
      d.fine_grid = cfg.refine_grid;
    } else {
      d.fine.clear();
    }
  }
  return d;
}

DescriptorMatch matchDescriptor(const Descriptor& reference, const FaceGrid& region,
                                const DescriptorConfig& cfg) {
  DescriptorMatch m;
  const std::string err = cfg.validate();
  if (!err.empty()) {
    m.message = err;
    return m;
  }
  if (reference.grid != cfg.grid || reference.harmonic_m != cfg.harmonic_m ||
      reference.values.size() != static_cast<size_t>(2 * cfg.grid * cfg.grid)) {
    m.message = "reference descriptor was computed with another grid or m";
    return m;
  }
  const int p = cfg.grid * cellSamples(cfg);
  const int wa = windowSamples(cfg.search_half_across_mm, cfg.sample_mm);
  const int wl = windowSamples(cfg.search_half_along_mm, cfg.sample_mm);
  // The centred patch starts at (size - p) / 2; window offsets move it by -w..w.
  const int c_mid = (region.cols - p) / 2, r_mid = (region.rows - p) / 2;
  const Channels ch = makeChannels(region, cfg);
  std::vector<double> dist(static_cast<size_t>((2 * wa + 1) * (2 * wl + 1)),
                           std::numeric_limits<double>::infinity());
  std::vector<float> d;
  for (int j = -wl; j <= wl; ++j) {
    for (int i = -wa; i <= wa; ++i) {
      if (descriptorAt(ch, c_mid + i, r_mid + j, cfg, d, nullptr)) {
        dist[static_cast<size_t>((j + wl) * (2 * wa + 1) + (i + wa))] =
            l2(d.data(), reference.values.data(), d.size());
      }
    }
  }
  const int best = argminFinite(dist);
  m = pickBest(dist, best, wa, wl, region.pitch_mm, cfg.h1);
  if (best >= 0) {
    const int bj = best / (2 * wa + 1);
    m.on_window_edge_along = wl > 0 && (bj == 0 || bj == 2 * wl);
  }
  m.coarse_across_mm = m.across_mm;
  m.coarse_along_mm = m.along_mm;
  if (!m.matched || cfg.refine_grid <= 0 || reference.fine_grid != cfg.refine_grid ||
      reference.fine.size() != static_cast<size_t>(2 * cfg.refine_grid * cfg.refine_grid)) {
    return m;
  }
  // The fine D over the same patch, at the samples within refine_half_mm of the coarse match's
  // nearest sample; its own nearest, refined by the same parabolas, is the position. A window of
  // no sample either side (refine_half_mm 0) is no refinement; a nearest on the window's edge
  // may have its true minimum beyond it and keeps the coarse position.
  const int wr = windowSamples(cfg.refine_half_mm, cfg.sample_mm);
  if (wr < 1) return m;
  const FineLayout fl = fineLayout(cfg);
  const int pf = fl.cfg.grid * cellSamples(fl.cfg);
  const int na = 2 * wa + 1;
  const int bi = best % na - wa, bj = best / na - wl;
  const int nf = 2 * wr + 1;
  std::vector<double> fine(static_cast<size_t>(nf * nf), std::numeric_limits<double>::infinity());
  for (int j = -wr; j <= wr; ++j) {
    for (int i = -wr; i <= wr; ++i) {
      const int c0 = c_mid + bi + i + fl.offset, r0 = r_mid + bj + j + fl.offset;
      // Only where every sample of the patch has its gradient (the grid's outer ring has none).
      if (c0 < 1 || r0 < 1 || c0 + pf > region.cols - 1 || r0 + pf > region.rows - 1) continue;
      if (descriptorAt(ch, c0, r0, fl.cfg, d, nullptr)) {
        fine[static_cast<size_t>((j + wr) * nf + (i + wr))] = l2(d.data(), reference.fine.data(), d.size());
      }
    }
  }
  const int fbest = argminFinite(fine);
  if (fbest < 0) return m;
  const int fi = fbest % nf - wr, fj = fbest / nf - wr;
  if (std::abs(fi) == wr || std::abs(fj) == wr) return m;
  const DescriptorMatch f = pickBest(fine, fbest, wr, wr, region.pitch_mm, std::numeric_limits<double>::infinity());
  m.across_mm = bi * region.pitch_mm + f.across_mm;
  m.along_mm = bj * region.pitch_mm + f.along_mm;
  m.refined = true;
  return m;
}

DescriptorMatch matchSiftBaseline(const FaceGrid& patch, const FaceGrid& region,
                                  const DescriptorConfig& cfg, double h1_sift) {
  DescriptorMatch m;
  const int p = cfg.grid * cellSamples(cfg);
  const int wa = windowSamples(cfg.search_half_across_mm, cfg.sample_mm);
  const int wl = windowSamples(cfg.search_half_along_mm, cfg.sample_mm);
  // OpenCV's SIFT window is 4 cells of 1.5 * size: 6 * size pixels for the same patch.
  const float size = static_cast<float>(p) / 6.0f;
  auto sift = cv::SIFT::create();
  const auto keypoint = [&](double x, double y) {
    cv::KeyPoint kp(static_cast<float>(x), static_cast<float>(y), size, 0.0f);
    kp.octave = 0;
    return kp;
  };
  std::vector<cv::KeyPoint> ref_kp{keypoint(0.5 * (patch.cols - 1), 0.5 * (patch.rows - 1))};
  cv::Mat ref_desc;
  sift->compute(toU8(patch), ref_kp, ref_desc);
  if (ref_desc.rows != 1) {
    m.message = "OpenCV SIFT gave no descriptor at the reference keypoint";
    return m;
  }
  // Window positions as keypoints; remember which survive (compute drops some at borders).
  std::vector<cv::KeyPoint> kps;
  kps.reserve(static_cast<size_t>((2 * wa + 1) * (2 * wl + 1)));
  const double c_mid = (region.cols - p) / 2 + 0.5 * (p - 1);
  const double r_mid = (region.rows - p) / 2 + 0.5 * (p - 1);
  for (int j = -wl; j <= wl; ++j) {
    for (int i = -wa; i <= wa; ++i) {
      cv::KeyPoint kp = keypoint(c_mid + i, r_mid + j);
      kp.class_id = (j + wl) * (2 * wa + 1) + (i + wa);
      kps.push_back(kp);
    }
  }
  cv::Mat desc;
  sift->compute(toU8(region), kps, desc);
  std::vector<double> dist(static_cast<size_t>((2 * wa + 1) * (2 * wl + 1)),
                           std::numeric_limits<double>::infinity());
  cv::Mat ref_n;
  cv::normalize(ref_desc, ref_n);
  for (int k = 0; k < desc.rows && k < static_cast<int>(kps.size()); ++k) {
    cv::Mat dn;
    cv::normalize(desc.row(k), dn);
    dist[static_cast<size_t>(kps[static_cast<size_t>(k)].class_id)] = cv::norm(dn, ref_n);
  }
  return pickBest(dist, argminFinite(dist), wa, wl, region.pitch_mm, h1_sift);
}

DescriptorLocation locateByDescriptor(const Descriptor& d2d, const FacePlaneView& view,
                                      const cv::Mat& intensity, const PointCloud& cloud,
                                      const DescriptorConfig& cfg) {
  DescriptorLocation out;
  if (!cloud.intrinsics) {
    out.message = "the 3D frame has no intrinsics: the intensity image cannot be sampled";
    return out;
  }
  const PinholeIntrinsics& k = *cloud.intrinsics;
  const FaceGrid region = sampleOblique(intensity, k, view, searchSamplesAcross(cfg),
                                        searchSamplesAlong(cfg), cfg.sample_mm);
  out.match = matchDescriptor(d2d, region, cfg);
  if (!out.match.matched) {
    out.message = out.match.message;
    return out;
  }
  out.plane_point_m = view.pointAt(out.match.across_mm, out.match.along_mm);
  out.point_cam_m = out.plane_point_m;
  // The 3D point from the measured depth: a plane fitted to the valid points around the
  // matched pixel, cut by the pixel's ray (a median depth would be off by the plane's slope
  // across the rounding to a pixel: 0.2 mm on a face at 45 degrees).
  const Eigen::Vector3d& q = out.plane_point_m;
  if (cloud.height > 1 && q.z() > 0.0) {
    const double u = k.fx_px * q.x() / q.z() + k.cx_px;
    const double v = k.fy_px * q.y() / q.z() + k.cy_px;
    const int uc = static_cast<int>(std::lround(u)), vc = static_cast<int>(std::lround(v));
    PlaneAccumulator acc;
    for (int dv = -cfg.depth_radius_px; dv <= cfg.depth_radius_px; ++dv) {
      for (int du = -cfg.depth_radius_px; du <= cfg.depth_radius_px; ++du) {
        const int uu = uc + du, vv = vc + dv;
        if (uu < 0 || vv < 0 || uu >= cloud.width || vv >= cloud.height) continue;
        const Eigen::Vector3f& p = cloud.at(vv, uu);
        if (p.allFinite()) acc.add(p.cast<double>());
      }
    }
    Plane local;
    const Eigen::Vector3d ray((u - k.cx_px) / k.fx_px, (v - k.cy_px) / k.fy_px, 1.0);
    if (acc.n >= cfg.min_depth_samples && acc.fit(local) && std::abs(local.normal.dot(ray)) > 1e-6) {
      const double t = -local.offset_m / local.normal.dot(ray);
      if (t > 0.0) {
        out.point_cam_m = t * ray;
        out.from_depth = true;
      }
    }
  }
  out.ok = true;
  return out;
}

}  // namespace billetmark::pipeline
