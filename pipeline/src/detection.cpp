#include "pipeline/detection.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <sstream>

namespace billetmark::pipeline {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMadToSigma = 1.4826;
constexpr double kPi = 3.14159265358979323846;

std::string joinProblems(std::ostringstream& s) {
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

double medianOf(std::vector<double>& v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

/// A frame kept for the start and end of lines and for descriptors.
struct HeldFrame {
  cv::Mat image;
  double base_mm = 0.0;  // along position of processing index 0 (the smallest along)
  int index = 0;
  double shift_px = 0.0;  // the face's centre in this frame minus where it was calibrated
};

/// Lines are tracked in face columns: image columns less the frame's shift_px (the column the
/// point would have with the face where it was calibrated). A billet pushed across between two
/// frames moves its lines in the image, not on its face.
struct TrackPoint {
  long strip;
  double along_mm;
  double x_px;  ///< face column
  double amplitude;
  double snr;
  double width_px;
  double pixel_sigma;
};

struct Track {
  std::vector<TrackPoint> pts;
  long first_strip = 0;
  long last_strip = 0;
  bool open_at_start = false;
  bool blind = false;
  double occluded_mm = -kInf;  // last strip where a wide indication covered the line
  bool wide = false;  // made of peaks wider than max_width: a clump or glow, never a flaw's part
  mutable size_t fit_n = 0;  // points the cached fit was made from
  mutable double fit_a = 0, fit_b = 0;
  bool start_done = false;
  double start_mm = 0.0;
  std::optional<Descriptor> descriptor;
  std::string descriptor_note;

  void add(const TrackPoint& p) {
    if (pts.empty() || p.strip < first_strip) first_strip = p.strip;
    if (pts.empty() || p.strip > last_strip) last_strip = p.strip;
    pts.push_back(p);
  }
  /// Robust line x = a + b * along: least squares, then again without the points more than
  /// three robust sigmas (at least a pixel) off it; a crossing scratch or a clump on the line
  /// does not bend it.
  void fit(double& a, double& b, bool exact = true) const {
    // While linking, a long line's fit is refreshed every 1/32 of its length (refitting at
    // every strip makes linking quadratic in the line's length); results use the exact fit.
    if (fit_n == pts.size() || (!exact && fit_n > 0 && pts.size() < fit_n + std::max<size_t>(1, fit_n / 32))) {
      a = fit_a;
      b = fit_b;
      return;
    }
    std::vector<char> use(pts.size(), 1);
    a = pts.back().x_px;
    b = 0.0;
    const double a_ref = pts.front().along_mm;
    for (int pass = 0; pass < 3; ++pass) {
      double n = 0, s_a = 0, s_x = 0, s_aa = 0, s_ax = 0;
      for (size_t i = 0; i < pts.size(); ++i) {
        if (!use[i]) continue;
        const double al = pts[i].along_mm - a_ref;
        n += 1;
        s_a += al;
        s_x += pts[i].x_px;
        s_aa += al * al;
        s_ax += al * pts[i].x_px;
      }
      if (n < 1) break;
      const double den = n * s_aa - s_a * s_a;
      b = (n >= 2 && std::abs(den) > 1e-9) ? (n * s_ax - s_a * s_x) / den : 0.0;
      a = (s_x - b * s_a) / n - b * a_ref;
      std::vector<double> res;
      res.reserve(pts.size());
      for (const auto& p : pts) res.push_back(std::abs(p.x_px - (a + b * p.along_mm)));
      std::vector<double> tmp = res;
      const double cut = std::max(1.0, 3.0 * kMadToSigma * medianOf(tmp));
      for (size_t i = 0; i < pts.size(); ++i) use[i] = res[i] <= cut;
    }
    fit_n = pts.size();
    fit_a = a;
    fit_b = b;
  }
  double slopePxPerMm(bool exact = true) const {
    double a, b;
    fit(a, b, exact);
    return b;
  }
  double xAt(double along) const {
    double a, b;
    fit(a, b);
    return a + b * along;
  }
  /// Where the line is expected at `along`: the median of its last points moved by the fitted
  /// slope, the slope bounded by the angle tolerance and trusted only once enough points carry it.
  double predict(double along, double max_slope_px_per_mm) const {
    const size_t n = std::min<size_t>(pts.size(), 5);
    std::vector<double> xs, as;
    for (size_t i = pts.size() - n; i < pts.size(); ++i) {
      xs.push_back(pts[i].x_px);
      as.push_back(pts[i].along_mm);
    }
    const double x0 = medianOf(xs), a0 = medianOf(as);
    const double b = pts.size() >= 10 ? std::clamp(slopePxPerMm(false), -max_slope_px_per_mm,
                                                    max_slope_px_per_mm)
                                      : 0.0;
    return x0 + b * (along - a0);
  }
  /// Median amplitude of the last points.
  double recentAmplitude() const {
    const size_t n = std::min<size_t>(pts.size(), 9);
    std::vector<double> v;
    for (size_t i = pts.size() - n; i < pts.size(); ++i) v.push_back(pts[i].amplitude);
    return medianOf(v);
  }
  /// Median width of the last points.
  double recentWidth() const {
    const size_t n = std::min<size_t>(pts.size(), 9);
    std::vector<double> v;
    for (size_t i = pts.size() - n; i < pts.size(); ++i) v.push_back(pts[i].width_px);
    return medianOf(v);
  }
  /// Strips that carry a point (a merged line may hold two points of one strip).
  long stripsWithPoints() const {
    std::vector<long> ids;
    ids.reserve(pts.size());
    for (const auto& p : pts) ids.push_back(p.strip);
    std::sort(ids.begin(), ids.end());
    return static_cast<long>(std::unique(ids.begin(), ids.end()) - ids.begin());
  }
  /// Takes over the other line's points (the two were one line seen as two).
  void absorb(const Track& o) {
    std::vector<TrackPoint> all = pts;
    all.insert(all.end(), o.pts.begin(), o.pts.end());
    std::stable_sort(all.begin(), all.end(),
                     [](const TrackPoint& a, const TrackPoint& b) { return a.along_mm < b.along_mm; });
    const bool other_first = o.firstAlong() < firstAlong();
    pts.clear();
    fit_n = 0;
    for (const auto& p : all) add(p);
    open_at_start = open_at_start || o.open_at_start;
    blind = blind || o.blind;
    if (other_first) {
      start_done = o.start_done;
      start_mm = o.start_mm;
      descriptor = o.descriptor;
      descriptor_note = o.descriptor_note;
    }
  }
  double lastAlong() const { return pts.back().along_mm; }
  double firstAlong() const { return pts.front().along_mm; }
};

/// Maximum grey level and share of saturated pixels, on every fourth row (plenty to tell a blank
/// or saturated frame; `saturated` is scaled back to the whole frame).
template <typename T>
void blindStats(const cv::Mat& frame, int sat, int& max_v, std::size_t& saturated) {
  T mx = 0;
  std::size_t n = 0;
  int rows = 0;
  const T s = static_cast<T>(std::min<int>(sat, std::numeric_limits<T>::max()));
  for (int r = 0; r < frame.rows; r += 4, ++rows) {
    const T* p = frame.ptr<T>(r);
    for (int c = 0; c < frame.cols; ++c) {
      mx = std::max(mx, p[c]);
      n += p[c] >= s;
    }
  }
  max_v = mx;
  saturated = rows > 0 ? n * static_cast<std::size_t>(frame.rows) / static_cast<std::size_t>(rows) : 0;
}

}  // namespace

const char* toString(RejectReason r) {
  switch (r) {
    case RejectReason::kTooShort: return "too_short";
    case RejectReason::kTooWide: return "too_wide";
    case RejectReason::kTooTilted: return "too_tilted";
    case RejectReason::kAtFaceEdge: return "at_face_edge";
    case RejectReason::kLowContrast: return "low_contrast";
    case RejectReason::kSparse: return "sparse";
    case RejectReason::kBeyondTail: return "beyond_tail";
  }
  return "?";
}

const char* toString(FrameStatus s) {
  switch (s) {
    case FrameStatus::kOk: return "ok";
    case FrameStatus::kInvalidConfig: return "invalid_config";
    case FrameStatus::kWrongSize: return "wrong_size";
    case FrameStatus::kWrongType: return "wrong_type";
    case FrameStatus::kOutOfOrder: return "out_of_order";
    case FrameStatus::kBlank: return "blank";
    case FrameStatus::kSaturated: return "saturated";
    case FrameStatus::kBeyondTail: return "beyond_tail";
  }
  return "?";
}

std::string DetectionCameraConfig::validate() const {
  std::ostringstream s;
  if (width_px < 16 || height_px < 16) s << "camera.width_px and height_px must be >= 16; ";
  if (!(mm_per_px > 0.0) || !std::isfinite(mm_per_px)) s << "camera.mm_per_px must be > 0; ";
  if (!(mm_per_px_along > 0.0) || !std::isfinite(mm_per_px_along)) {
    s << "camera.mm_per_px_along must be > 0; ";
  }
  if (!std::isfinite(x_origin_px)) s << "camera.x_origin_px must be finite; ";
  if (!(counts_per_mm > 0.0) || !std::isfinite(counts_per_mm)) {
    s << "camera.counts_per_mm must be > 0; ";
  }
  if (!std::isfinite(face_min_x2d_mm) || !std::isfinite(face_max_x2d_mm)) {
    s << "camera.face_min_x2d_mm and face_max_x2d_mm must be finite; ";
  }
  if (!(billet_length_mm >= 0.0)) s << "camera.billet_length_mm must be >= 0; ";
  if (saturation_level < 0) s << "camera.saturation_level must be >= 0; ";
  return joinProblems(s);
}

void DetectionConfig::setCornerRadius(double radius_mm) {
  edge_margin_mm = kSharpEdgeMarginMm + radius_mm;
  edge_glow_inset_mm = (1.0 - 1.0 / std::sqrt(2.0)) * radius_mm;
}

std::string DetectionConfig::validate() const {
  std::ostringstream s;
  if (strip_rows < 2 || strip_rows > 256) s << "detection.strip_rows must be 2..256; ";
  if (!(background_window_mm > 0.0)) s << "detection.background_window_mm must be > 0; ";
  if (!(background_guard_mm >= 0.0)) s << "detection.background_guard_mm must be >= 0; ";
  if (!(peak_threshold_sigma > 0.0)) s << "detection.peak_threshold_sigma must be > 0; ";
  if (!(max_width_mm > 0.0)) s << "detection.max_width_mm must be > 0; ";
  if (!(min_length_mm >= 0.0)) s << "detection.min_length_mm must be >= 0; ";
  if (!(angle_tolerance_deg > 0.0 && angle_tolerance_deg < 45.0)) {
    s << "detection.angle_tolerance_deg must be in (0, 45); ";
  }
  if (!(max_gap_mm >= 0.0)) s << "detection.max_gap_mm must be >= 0; ";
  if (!(min_fill >= 0.0 && min_fill <= 1.0)) s << "detection.min_fill must be in [0, 1]; ";
  if (!(min_contrast_sigma >= 0.0)) s << "detection.min_contrast_sigma must be >= 0; ";
  if (!(edge_margin_mm >= 0.0)) s << "detection.edge_margin_mm must be >= 0; ";
  if (!(link_tolerance_mm > 0.0)) s << "detection.link_tolerance_mm must be > 0; ";
  if (!(amplitude_ratio > 1.0)) s << "detection.amplitude_ratio must be > 1; ";
  if (!(width_ratio > 1.0)) s << "detection.width_ratio must be > 1; ";
  if (!(blank_max_fraction >= 0.0 && blank_max_fraction < 1.0)) {
    s << "detection.blank_max_fraction must be in [0, 1); ";
  }
  if (!(saturated_fraction > 0.0 && saturated_fraction <= 1.0)) {
    s << "detection.saturated_fraction must be in (0, 1]; ";
  }
  if (!(edge_search_mm > 0.0)) s << "detection.edge_search_mm must be > 0; ";
  if (!(edge_pair_tolerance_mm >= 0.0)) s << "detection.edge_pair_tolerance_mm must be >= 0; ";
  if (!(edge_glow_inset_mm >= 0.0)) s << "detection.edge_glow_inset_mm must be >= 0; ";
  if (!(edge_step_tolerance_mm >= 0.0)) s << "detection.edge_step_tolerance_mm must be >= 0; ";
  if (!(edge_step_balance >= 0.0 && edge_step_balance <= 1.0)) s << "detection.edge_step_balance must be in [0, 1]; ";
  if (!(edge_peak_ratio >= 1.0)) s << "detection.edge_peak_ratio must be >= 1; ";
  if (!(edge_single_band_near_mm >= 0.0 && edge_single_band_far_mm > edge_single_band_near_mm)) {
    s << "detection.edge_single_band_near_mm must be >= 0 and below detection.edge_single_band_far_mm; ";
  }
  if (!(edge_single_face_ratio >= 1.0)) s << "detection.edge_single_face_ratio must be >= 1; ";
  const std::string d = descriptor.validate();
  if (!d.empty()) s << d << "; ";
  return joinProblems(s);
}

struct FlawDetector::Impl {
  Face face;
  DetectionCameraConfig cam;
  DetectionConfig cfg;
  std::string config_error;

  int frame_index = 0;
  std::optional<std::int64_t> last_count;
  double covered_until = -kInf;  // along position up to which rows have been processed
  double stream_start = kInf;
  std::vector<std::pair<double, double>> gaps;  // stretches between frames no frame showed, mm
  long strip_counter = 0;
  bool finished = false;

  std::deque<HeldFrame> held;
  std::vector<Track> open;
  std::vector<DetectedFlaw> done;
  std::vector<RejectedLine> rejected_lines;
  std::vector<StripPeak> peaks;
  std::vector<FrameReport> reports;
  int next_id = 1;

  // Scratch buffers, reused.
  std::vector<double> profile, prefix, residual, scratch;
  std::vector<std::uint32_t> sums;

  double stripMm() const { return cfg.strip_rows * cam.mm_per_px_along; }
  int rowOf(int k) const { return cam.rows_toward_tail ? k : cam.height_px - 1 - k; }
  double toX2d(double col) const { return toX2dWith(col, 0.5 * (edge_col_min + edge_col_max)); }
  /// x_2d of a face column (TrackPoint): the frame's shift is out of it, so the calibrated
  /// mapping holds. With the edges tracked, that is x_2d from the face's centre as seen in the
  /// line's own frames (a twisted billet's face moves across the image along its length, and a
  /// pushed billet from one frame to the next).
  double faceColToX2d(double face_col) const {
    return (cam.flip_columns ? (cam.x_origin_px - face_col) : (face_col - cam.x_origin_px)) * cam.mm_per_px;
  }
  double toX2dWith(double col, double centre_col) const {
    if (edges_valid) {
      // Eq. 4's x_2d from the face's centre as seen, midway between the glow of its two corners
      // (the billet may have moved across or up since the camera was calibrated). The midpoint
      // does not depend on how far inside the edges the glow peaks; the scale is calibrated.
      const double centre_mm = 0.5 * (cam.face_min_x2d_mm + cam.face_max_x2d_mm);
      return centre_mm + (cam.flip_columns ? (centre_col - col) : (col - centre_col)) * cam.mm_per_px;
    }
    return (cam.flip_columns ? (cam.x_origin_px - col) : (col - cam.x_origin_px)) * cam.mm_per_px;
  }
  double nominalCol(double x2d) const {
    return cam.flip_columns ? cam.x_origin_px - x2d / cam.mm_per_px
                            : cam.x_origin_px + x2d / cam.mm_per_px;
  }

  // The face's edges in the image, from the corner glow (running medians over recent frames).
  bool edges_valid = false;
  double edge_col_min = 0.0, edge_col_max = 0.0;
  std::deque<double> edge_hist_min, edge_hist_max;
  std::vector<double> frame_profile;
  std::vector<double> edge_prefix;

  /// The last frame's own pair of glow columns (sub-pixel), NaN when not found or taken for a
  /// misread edge (FrameReport::edge_lo_px, edge_hi_px).
  double frame_edge_lo = std::numeric_limits<double>::quiet_NaN();
  double frame_edge_hi = std::numeric_limits<double>::quiet_NaN();
  /// The centre of the last pair taken as the frame's own (NaN before the first), and of the
  /// last frame's pair whether taken or not (NaN when it had none).
  double last_own_centre = std::numeric_limits<double>::quiet_NaN();
  double last_found_centre = std::numeric_limits<double>::quiet_NaN();
  /// Finds the glow peak near each nominal face edge in the frame's column profile, and returns
  /// the frame's shift_px: its own pair's centre when found within the pair tolerance of the
  /// running medians' (a jump beyond that is taken for a misread edge), else theirs.
  template <typename T>
  double trackEdges(const cv::Mat& img) {
    frame_edge_lo = frame_edge_hi = std::numeric_limits<double>::quiet_NaN();
    if (!cfg.track_face_edges || !faceKnown()) return 0.0;
    const int W = img.cols;
    frame_profile.assign(static_cast<size_t>(W), 0.0);
    for (int r = 0; r < img.rows; r += 4) {
      const T* p = img.ptr<T>(r);
      for (int c = 0; c < W; ++c) frame_profile[static_cast<size_t>(c)] += p[c];
    }
    // Column profile smoothed over +-0.5 mm (prefix sums).
    const int half = std::max(1, static_cast<int>(std::lround(0.5 / cam.mm_per_px)));
    edge_prefix.assign(static_cast<size_t>(W) + 1, 0.0);
    for (int c = 0; c < W; ++c) edge_prefix[static_cast<size_t>(c) + 1] = edge_prefix[static_cast<size_t>(c)] + frame_profile[static_cast<size_t>(c)];
    auto smooth = [&](int c) {
      const int lo = std::max(0, c - half), hi = std::min(W - 1, c + half);
      return (edge_prefix[static_cast<size_t>(hi) + 1] - edge_prefix[static_cast<size_t>(lo)]) / (hi - lo + 1);
    };
    // The two corners' glow lie one face width apart: the pair of columns that far apart (within
    // the tolerance) whose levels have the largest product (both bright, not one very bright),
    // each a distinct peak of its own window. A bright flaw near one edge has no partner at the
    // other, and a billet rolled or shifted by more than the tolerance is still found (the pair
    // moves as one, not each edge on its own).
    const double inset = cfg.edge_glow_inset_mm;
    const double search = cfg.edge_search_mm / cam.mm_per_px;
    const double tol = cfg.edge_pair_tolerance_mm / cam.mm_per_px;
    const double ca = nominalCol(cam.face_min_x2d_mm + inset), cb = nominalCol(cam.face_max_x2d_mm - inset);
    const double sep = cb - ca;
    // Around where the camera was calibrated and around the tracked edges: a billet whose face
    // has wandered across the view (a bowed billet's sections) is looked for where it is.
    const double ta = edges_valid ? edge_col_min : ca, tb = edges_valid ? edge_col_max : cb;
    const int a_lo = std::max(0, static_cast<int>(std::floor(std::min(ca, ta) - search)));
    const int a_hi = std::min(W - 1, static_cast<int>(std::ceil(std::max(ca, ta) + search)));
    double best = -1.0;
    int ba = -1, bb = -1;
    for (int c = a_lo; c <= a_hi; ++c) {
      const int b_lo = std::max(0, static_cast<int>(std::floor(c + sep - tol)));
      const int b_hi = std::min(W - 1, static_cast<int>(std::ceil(c + sep + tol)));
      if (b_hi < b_lo) continue;
      const double va = smooth(c);
      for (int d = b_lo; d <= b_hi; ++d) {
        const double v = va * smooth(d);
        if (v > best) {
          best = v;
          ba = c;
          bb = d;
        }
      }
    }
    // Each a distinct peak: above edge_peak_ratio (1.3) times the mean of the profile within
    // +-search/2 of it.
    // A column at the image border is no peak: the face may run on beyond it.
    auto distinct = [&](int c) {
      if (c <= half || c >= W - 1 - half) return false;
      const int r = std::max(2, static_cast<int>(0.5 * search));
      const int lo = std::max(0, c - r), hi = std::min(W - 1, c + r);
      const double mean = (edge_prefix[static_cast<size_t>(hi) + 1] - edge_prefix[static_cast<size_t>(lo)]) / (hi - lo + 1);
      return smooth(c) > cfg.edge_peak_ratio * mean;
    };
    const double nominal_centre = 0.5 * (ca + cb);
    double centre = edges_valid ? 0.5 * (edge_col_min + edge_col_max) : nominal_centre;
    const bool pair_found = ba >= 0 && distinct(ba) && distinct(bb) &&
                            std::abs(bb - ba) > 0.5 * (cam.face_max_x2d_mm - cam.face_min_x2d_mm) / cam.mm_per_px;
    // One edge in view: a step that carried the other edge past the image border (a billet
    // thrown across the camera's view between two frames). A distinct peak whose partner, one tracked
    // face width away, lies beyond the border stands for the pair, at the tracked width.
    // Such an edge has the face on its inner side and the background, darker, on the other
    // (a bright line on the face has face on both): the mean level 2-5 mm either side of it
    // (edge_single_band_*), the inner edge_single_face_ratio (1.5) times the outer.
    auto faceOn = [&](int c, int inward) {
      const int m1 = std::max(1, static_cast<int>(std::lround(cfg.edge_single_band_near_mm / cam.mm_per_px)));
      const int m2 = std::max(m1 + 1, static_cast<int>(std::lround(cfg.edge_single_band_far_mm / cam.mm_per_px)));
      auto mean = [&](int from, int to) {
        const int lo = std::max(0, std::min(from, to)), hi = std::min(W - 1, std::max(from, to));
        if (hi - lo < m1) return std::numeric_limits<double>::quiet_NaN();
        return (edge_prefix[static_cast<size_t>(hi) + 1] - edge_prefix[static_cast<size_t>(lo)]) / (hi - lo + 1);
      };
      const double in = mean(c + inward * m1, c + inward * m2), out = mean(c - inward * m1, c - inward * m2);
      return std::isfinite(in) && std::isfinite(out) && in > cfg.edge_single_face_ratio * out;
    };
    double single_a = 0.0, single_b = 0.0;
    bool best_single_found = false, single_seen_is_a = false;
    if (!pair_found && edges_valid) {
      // The face-min edge's partner lies `width` columns from it (negative with flipped columns).
      const double width = edge_col_max - edge_col_min;
      const int inward = width > 0.0 ? 1 : -1;
      auto outOfView = [&](double col) { return col < 0.0 || col > W - 1; };
      double best1 = -1.0;
      for (int c = a_lo; c <= a_hi; ++c) {
        if (outOfView(c + width) && distinct(c) && smooth(c) > best1 && faceOn(c, inward)) {
          best1 = smooth(c);
          single_a = c;
          single_b = c + width;
          best_single_found = single_seen_is_a = true;
        }
      }
      const int d_lo = std::max(0, static_cast<int>(std::floor(std::min(cb, tb) - search)));
      const int d_hi = std::min(W - 1, static_cast<int>(std::ceil(std::max(cb, tb) + search)));
      for (int d = d_lo; d <= d_hi; ++d) {
        if (outOfView(d - width) && distinct(d) && smooth(d) > best1 && faceOn(d, -inward)) {
          best1 = smooth(d);
          single_a = d - width;
          single_b = d;
          best_single_found = true;
          single_seen_is_a = false;
        }
      }
    }
    const bool found = pair_found || best_single_found;
    if (!found) last_found_centre = std::numeric_limits<double>::quiet_NaN();
    if (found) {
      const double a = pair_found ? ba : single_a, b = pair_found ? bb : single_b;
      // The pair to a fraction of a pixel (a parabola through each peak and its neighbours).
      auto refined = [&](int c) {
        if (c <= 0 || c >= W - 1) return static_cast<double>(c);
        const double l = smooth(c - 1), m0 = smooth(c), r = smooth(c + 1);
        const double den = l - 2.0 * m0 + r;
        return den < 0.0 ? c + std::clamp(0.5 * (l - r) / den, -0.5, 0.5) : static_cast<double>(c);
      };
      // The frame's own pair, when it lies within the tolerance of the running medians or of
      // the last frame's own pair (the medians lag a face that drifts across the image, as a
      // twisted billet's does); or a step of the billet (its head coming onto a roller, a
      // push), after which the medians start again from it: a pair of the medians' width
      // (edge_step_tolerance_mm), or one the frame before found there too. Any other pair is
      // taken for a misread edge.
      const double own = 0.5 * (a + b);
      const bool near_medians = !edges_valid || std::abs(own - centre) <= tol;
      const bool near_last_own = std::isfinite(last_own_centre) && std::abs(own - last_own_centre) <= tol;
      const bool same_width = pair_found && edges_valid && std::abs((b - a) - (edge_col_max - edge_col_min)) <=
                                                 cfg.edge_step_tolerance_mm / cam.mm_per_px;
      const bool seen_before = std::isfinite(last_found_centre) && std::abs(own - last_found_centre) <= tol;
      // A step that also turns the billet (thrown across between two frames, or rolled in the
      // groove) changes the face's width as seen, but moves both edges the same way and by
      // about as much (the lesser move at least edge_step_balance of the greater, and beyond
      // the step tolerance); a misread pair (a bright line taken for one edge) leaves one of
      // them where it was, within a pixel or two. Both moves beyond the pair tolerance is a step
      // too. (With one edge in view its partner moves with it: a step when it moved that far.)
      const double move_lo = a - edge_col_min, move_hi = b - edge_col_max;
      const double lesser = std::min(std::abs(move_lo), std::abs(move_hi));
      const double greater = std::max(std::abs(move_lo), std::abs(move_hi));
      const double step_tol = cfg.edge_step_tolerance_mm / cam.mm_per_px;
      const bool both_moved = edges_valid && (move_lo > 0.0) == (move_hi > 0.0) && move_lo != 0.0 &&
                              move_hi != 0.0 &&
                              (lesser > tol || (lesser > step_tol && lesser >= cfg.edge_step_balance * greater));
      const bool step = !near_medians && !near_last_own && (same_width || seen_before || both_moved);
      last_found_centre = own;
      if (step) {
        edge_hist_min.clear();
        edge_hist_max.clear();
      }
      if (near_medians || near_last_own || step) {
        centre = own;
        last_own_centre = own;
        if (pair_found) {
          frame_edge_lo = std::min(refined(ba), refined(bb));
          frame_edge_hi = std::max(refined(ba), refined(bb));
        } else {
          // The edge in view to a fraction of a pixel, the other at the tracked width from it.
          const double seen = single_seen_is_a ? refined(static_cast<int>(a)) : refined(static_cast<int>(b));
          const double other = single_seen_is_a ? seen + (b - a) : seen - (b - a);
          frame_edge_lo = std::min(seen, other);
          frame_edge_hi = std::max(seen, other);
        }
      }
      edge_hist_min.push_back(a);
      edge_hist_max.push_back(b);
      if (edge_hist_min.size() > 9) {
        edge_hist_min.pop_front();
        edge_hist_max.pop_front();
      }
      std::vector<double> va(edge_hist_min.begin(), edge_hist_min.end());
      std::vector<double> vb(edge_hist_max.begin(), edge_hist_max.end());
      edge_col_min = medianOf(va);
      edge_col_max = medianOf(vb);
      edges_valid = true;
    }
    return centre - nominal_centre;
  }
  double toCol(double x2d) const {
    if (edges_valid) {
      const double centre_mm = 0.5 * (cam.face_min_x2d_mm + cam.face_max_x2d_mm);
      const double centre_col = 0.5 * (edge_col_min + edge_col_max);
      const double d = (x2d - centre_mm) / cam.mm_per_px;
      return cam.flip_columns ? centre_col - d : centre_col + d;
    }
    return nominalCol(x2d);
  }
  bool faceKnown() const { return cam.face_max_x2d_mm > cam.face_min_x2d_mm; }
  int bgGuardPx() const { return static_cast<int>(std::lround(cfg.background_guard_mm / cam.mm_per_px)); }
  int bgWindowPx() const {
    return std::max(1, static_cast<int>(std::lround(cfg.background_window_mm / cam.mm_per_px)));
  }
  int saturation(const cv::Mat& m) const {
    if (cam.saturation_level > 0) return cam.saturation_level;
    return m.depth() == CV_8U ? 255 : 65535;
  }

  /// Grey value at (row, col) of a held frame as double.
  static double px(const cv::Mat& m, int r, int c) {
    return m.depth() == CV_8U ? m.at<unsigned char>(r, c) : m.at<std::uint16_t>(r, c);
  }

  /// The held frame whose rows cover `along` (newest first), and the processing index there.
  const HeldFrame* frameAt(double along, int& k) const {
    for (auto it = held.rbegin(); it != held.rend(); ++it) {
      const double kk = (along - it->base_mm) / cam.mm_per_px_along;
      const int ki = static_cast<int>(std::lround(kk));
      if (ki >= 0 && ki < cam.height_px) {
        k = ki;
        return &*it;
      }
    }
    return nullptr;
  }

  /// Band residual of one row at face column x: mean over the band minus the darker side window.
  bool bandResidual(double along, double x_col, int half_band, double& value) const {
    if (cam.billet_length_mm > 0.0 && along > cam.billet_length_mm) return false;
    int k = 0;
    const HeldFrame* f = frameAt(along, k);
    if (!f) return false;
    const int r = rowOf(k);
    const int c = static_cast<int>(std::lround(x_col + f->shift_px));
    const int g = bgGuardPx() + half_band, w = bgWindowPx();
    if (c - g - w < 0 || c + g + w >= f->image.cols) return false;
    double band = 0, left = 0, right = 0;
    for (int i = -half_band; i <= half_band; ++i) band += px(f->image, r, c + i);
    for (int i = 1; i <= w; ++i) {
      left += px(f->image, r, c - g - i);
      right += px(f->image, r, c + g + i);
    }
    band /= (2 * half_band + 1);
    value = band - std::min(left, right) / w;
    return true;
  }

  int halfBand(const Track& t) const {
    std::vector<double> w;
    for (const auto& p : t.pts) w.push_back(p.width_px);
    return std::max(1, static_cast<int>(std::lround(0.35 * medianOf(w))));
  }

  /// Where the band residual along the line crosses half its amplitude, scanning from the
  /// line's first detections toward `from_mm` (start: backward, end: forward).
  std::optional<double> refineEnd(const Track& t, bool at_start) const {
    const int hb = halfBand(t);
    const double mpa = cam.mm_per_px_along;
    const double sm = stripMm();
    // Amplitude from the rows of the line's own strips near that end.
    const size_t n = std::min<size_t>(t.pts.size(), 4);
    std::vector<double> amp;
    for (size_t i = 0; i < n; ++i) {
      const TrackPoint& p = at_start ? t.pts[i] : t.pts[t.pts.size() - 1 - i];
      for (double d = -0.4 * sm; d <= 0.4 * sm; d += mpa) {
        double v;
        if (bandResidual(p.along_mm + d, t.xAt(p.along_mm + d), hb, v)) amp.push_back(v);
      }
    }
    if (amp.size() < 4) return std::nullopt;
    const double half = 0.5 * medianOf(amp);
    if (!(half > 0.0)) return std::nullopt;
    // Scan from outside the line inward; the first run of 3 rows above half is the edge.
    const double anchor = at_start ? t.firstAlong() : t.lastAlong();
    const double dir = at_start ? 1.0 : -1.0;
    const double outside = anchor - dir * 1.5 * sm;
    const int steps = static_cast<int>(std::ceil(3.0 * sm / mpa));
    double prev_pos = outside, prev_val = 0.0;
    bool have_prev = false;
    int run = 0;
    double cross = 0.0;
    for (int i = 0; i <= steps; ++i) {
      const double pos = outside + dir * i * mpa;
      double v;
      if (!bandResidual(pos, t.xAt(pos), hb, v)) {
        have_prev = false;
        run = 0;
        continue;
      }
      if (v >= half) {
        if (run == 0) {
          // Interpolated crossing between the previous row and this one.
          if (have_prev && prev_val < half) {
            cross = prev_pos + dir * mpa * (half - prev_val) / (v - prev_val);
          } else {
            cross = pos - dir * 0.5 * mpa;
          }
        }
        if (++run >= 3) return cross;
      } else {
        run = 0;
      }
      prev_pos = pos;
      prev_val = v;
      have_prev = true;
    }
    return std::nullopt;
  }

  /// The gain that brings frame `other` to `ref` near `along`: the ratio of their sums over the
  /// rows both frames hold within kSeamReachMm of it (1 when they share none).
  template <class MapFn>
  float frameGain(const HeldFrame& ref, const HeldFrame& other, double along, int n, double pitch_mm,
                  const MapFn& mapIn) const {
    constexpr double kSeamReachMm = 15.0;  // more than a patch: the overlap's rows near the seam
    double sum_ref = 0.0, sum_other = 0.0;
    const int reach = static_cast<int>(std::ceil(kSeamReachMm / pitch_mm));
    for (int d = -reach; d <= reach; ++d) {
      const double a = along + d * pitch_mm;
      const double k_ref = (a - ref.base_mm) / cam.mm_per_px_along;
      const double k_oth = (a - other.base_mm) / cam.mm_per_px_along;
      if (k_ref < 1.0 || k_ref > cam.height_px - 2.0 || k_oth < 1.0 || k_oth > cam.height_px - 2.0) continue;
      const FaceGrid r1 = sampleImage(ref.image, mapIn(ref, a), n, 1, pitch_mm);
      const FaceGrid r2 = sampleImage(other.image, mapIn(other, a), n, 1, pitch_mm);
      for (int c = 0; c < n; ++c) {
        const float x = r1.values[static_cast<size_t>(c)], y = r2.values[static_cast<size_t>(c)];
        if (std::isfinite(x) && std::isfinite(y)) {
          sum_ref += x;
          sum_other += y;
        }
      }
    }
    if (!(sum_other > 0.0) || !(sum_ref > 0.0)) return 1.0f;
    return static_cast<float>(sum_ref / sum_other);
  }

  /// Descriptor D_2d at (x at start, start): the held frames resampled into face coordinates.
  void describeStart(Track& t) {
    if (!cfg.compute_descriptors) return;
    const DescriptorConfig& dc = cfg.descriptor;
    int k = 0;
    const HeldFrame* f = frameAt(t.start_mm, k);
    if (!f) {
      t.descriptor_note = "the frame holding the start is no longer available";
      return;
    }
    const int n = patchSamples(dc);
    const double half_mm = 0.5 * n * dc.sample_mm;
    // The margin (rows) by which frame h holds the face rows [lo, hi] along; < 0: it does not.
    const auto margin = [&](const HeldFrame& h, double lo, double hi) {
      const double k_lo = (lo - h.base_mm) / cam.mm_per_px_along;
      const double k_hi = (hi - h.base_mm) / cam.mm_per_px_along;
      return std::min(k_lo, cam.height_px - 1 - k_hi);
    };
    // The map of frame `h` whose origin is the face point `along` on the line's column.
    const auto mapIn = [&](const HeldFrame& h, double along) {
      FaceToImage map;
      map.col0 = t.xAt(t.start_mm) + h.shift_px;
      map.row0 = rowOf(0) + (along - h.base_mm) / cam.mm_per_px_along * (cam.rows_toward_tail ? 1.0 : -1.0);
      map.dcol_dacross = (cam.flip_columns ? -1.0 : 1.0) / cam.mm_per_px;
      map.drow_dalong = (cam.rows_toward_tail ? 1.0 : -1.0) / cam.mm_per_px_along;
      map.dcol_dalong = 0.0;
      map.drow_dacross = 0.0;
      return map;
    };
    // The patch from one frame where one holds it whole: the one that holds it furthest from
    // its edges (the least vignetting and distortion), the latest of equals.
    const double lo = t.start_mm - half_mm, hi = t.start_mm + half_mm;
    const HeldFrame* whole = nullptr;
    double whole_margin = 1.0;  // a row clear of the edge at least
    for (auto it = held.rbegin(); it != held.rend(); ++it) {
      const double m = margin(*it, lo, hi);
      if (m >= whole_margin && (!whole || m > whole_margin)) {
        whole = &*it;
        whole_margin = m;
      }
    }
    FaceGrid grid;
    if (whole) {
      grid = sampleImage(whole->image, mapIn(*whole, t.start_mm), n, n, dc.sample_mm);
    } else {
      // The patch straddles two frames (their overlap is narrower than the patch): each row of
      // samples from the frame that holds it furthest from its edge, in face columns.
      grid.cols = grid.rows = n;
      grid.pitch_mm = dc.sample_mm;
      grid.values.assign(static_cast<size_t>(n) * n, std::numeric_limits<float>::quiet_NaN());
      // Frames differ in brightness at their ends (vignetting, the light's falloff): a row from
      // another frame is brought to the start's by the gain that matches the two frames on the
      // rows they share near the start, measured once per frame.
      std::vector<std::pair<const HeldFrame*, float>> gains;
      for (int j = 0; j < n; ++j) {
        const double along = t.start_mm + (j - 0.5 * (n - 1)) * dc.sample_mm;
        const HeldFrame* best = nullptr;
        double best_margin = -1.0;
        for (const HeldFrame& h : held) {
          const double m = margin(h, along, along);
          if (m > best_margin) {
            best_margin = m;
            best = &h;
          }
        }
        if (!best || best_margin < 0.0) continue;
        FaceGrid row = sampleImage(best->image, mapIn(*best, along), n, 1, dc.sample_mm);
        if (best != f) {
          auto g = std::find_if(gains.begin(), gains.end(), [&](const auto& e) { return e.first == best; });
          if (g == gains.end()) {
            gains.emplace_back(best, frameGain(*f, *best, t.start_mm, n, dc.sample_mm, mapIn));
            g = gains.end() - 1;
          }
          for (float& v : row.values) v *= g->second;
        }
        std::copy(row.values.begin(), row.values.end(), grid.values.begin() + static_cast<std::ptrdiff_t>(j) * n);
      }
    }
    std::string note;
    t.descriptor = computeDescriptor(grid, dc, &note);
    if (!t.descriptor) t.descriptor_note = note;
  }

  void finalizeStart(Track& t) {
    const auto s = refineEnd(t, true);
    t.start_mm = s ? *s : t.firstAlong() - 0.5 * stripMm();
    t.start_done = true;
    describeStart(t);
  }

  /// Drops a lone point at either end that a gap separates from the line: a speck or a crossing
  /// scratch caught by the line's tolerance, not a part of it.
  void trimLoneEnds(Track& t) const {
    const double gap = 2.5 * stripMm();
    bool trimmed = false;
    while (t.pts.size() >= 3 && t.pts[t.pts.size() - 1].along_mm - t.pts[t.pts.size() - 2].along_mm > gap) {
      t.pts.pop_back();
      trimmed = true;
    }
    while (t.pts.size() >= 3 && t.pts[1].along_mm - t.pts[0].along_mm > gap) {
      t.pts.erase(t.pts.begin());
      t.start_done = false;  // the start moved: find it again
      trimmed = true;
    }
    if (trimmed) {
      t.fit_n = 0;
      t.first_strip = t.pts.front().strip;
      t.last_strip = t.pts.back().strip;
    }
  }

  void complete(Track& t, bool stream_end) {
    trimLoneEnds(t);
    if (!t.start_done) finalizeStart(t);
    const auto e = refineEnd(t, false);
    double end_mm = e ? *e : t.lastAlong() + 0.5 * stripMm();
    if (cam.billet_length_mm > 0.0) end_mm = std::min(end_mm, cam.billet_length_mm);  // ends at the tail
    const double slope = t.slopePxPerMm() * cam.mm_per_px;  // mm across per mm along
    std::vector<double> widths, snrs, contrasts;
    for (const auto& p : t.pts) {
      widths.push_back(p.width_px * cam.mm_per_px);
      snrs.push_back(p.snr);
      contrasts.push_back(p.pixel_sigma > 0 ? p.amplitude / p.pixel_sigma : 0.0);
    }
    const double width = medianOf(widths);
    double score = 0.0, contrast = 0.0;
    for (double v : snrs) score += v;
    for (double v : contrasts) contrast += v;
    score /= static_cast<double>(snrs.size());
    contrast /= static_cast<double>(contrasts.size());
    const double x2d = faceColToX2d(t.xAt(t.start_mm));
    const double mid_mm = 0.5 * (t.start_mm + end_mm);
    const double x2d_mid = faceColToX2d(t.xAt(mid_mm));
    const double length = std::max(0.0, end_mm - t.start_mm);
    const double spanned = static_cast<double>(t.last_strip - t.first_strip + 1);
    const double fill = static_cast<double>(t.stripsWithPoints()) / spanned;

    std::optional<RejectReason> why;
    const double tan_tol = std::tan(cfg.angle_tolerance_deg * kPi / 180.0);
    if (cam.billet_length_mm > 0.0 && t.start_mm >= cam.billet_length_mm) {
      why = RejectReason::kBeyondTail;
    } else if (t.pts.size() >= 3 && std::abs(slope) > tan_tol) {
      why = RejectReason::kTooTilted;
    } else if (width > cfg.max_width_mm) {
      why = RejectReason::kTooWide;
    } else if (faceKnown() && (x2d_mid - cam.face_min_x2d_mm < cfg.edge_margin_mm ||
                               cam.face_max_x2d_mm - x2d_mid < cfg.edge_margin_mm)) {
      why = RejectReason::kAtFaceEdge;
    } else if (length < cfg.min_length_mm) {
      why = RejectReason::kTooShort;
    } else if (fill < cfg.min_fill) {
      why = RejectReason::kSparse;
    } else if (contrast < cfg.min_contrast_sigma) {
      why = RejectReason::kLowContrast;
    }
    if (why) {
      rejected_lines.push_back({*why, x2d, t.start_mm, length, width, slope, score});
      return;
    }
    DetectedFlaw f;
    f.face = face;
    f.x2d_mm = x2d;
    f.start_mm = t.start_mm;
    f.length_mm = length;
    f.width_mm = width;
    f.score = score;
    f.contrast_sigma = contrast;
    f.slope = slope;
    f.open_at_start = t.open_at_start;
    f.crosses_blind_frame = t.blind;
    const double sm = stripMm();
    f.open_at_end = stream_end && (covered_until - t.lastAlong() <= 2.0 * sm ||
                                   (cam.billet_length_mm > 0 &&
                                    cam.billet_length_mm - end_mm <= 2.0 * sm));
    f.descriptor = t.descriptor;
    f.descriptor_note = t.descriptor ? std::string() : t.descriptor_note;
    done.push_back(std::move(f));
  }

  /// The open line that `t` continues or runs beside: same x within the link tolerance where
  /// they meet, and overlapping or closer than the bridgeable gap along.
  int collinearPartner(const Track& t, size_t self) const {
    const double tan_tol = std::tan(cfg.angle_tolerance_deg * kPi / 180.0);
    const double max_b = tan_tol / cam.mm_per_px;
    for (size_t j = 0; j < open.size(); ++j) {
      if (j == self) continue;
      const Track& o = open[j];
      if (o.wide != t.wide) continue;
      // The linking fit (refreshed every 1/32 of a line): an open line grows every strip, and its
      // exact fit at every short track that closes beside it would cost its whole length each time.
      if ((t.pts.size() >= 2 && std::abs(t.slopePxPerMm(false)) > max_b) ||
          (o.pts.size() >= 2 && std::abs(o.slopePxPerMm(false)) > max_b)) {
        continue;  // scratches are not merged into lines
      }
      const double lo = std::max(t.firstAlong(), o.firstAlong());
      const double hi = std::min(t.lastAlong(), o.lastAlong());
      if (lo - hi > cfg.max_gap_mm) continue;  // apart along
      const double at = 0.5 * (lo + hi);
      const double tol = cfg.link_tolerance_mm / cam.mm_per_px +
                         0.5 * std::max(t.pts.back().width_px, o.pts.back().width_px);
      const bool on_line = std::abs(t.predict(at, max_b) - o.predict(at, max_b)) <= tol;
      // A short track lying within a longer line's span, on it, is a piece of that line (seen
      // as a second peak where the line's brightness dips or its width splits it), whatever its
      // own width and brightness.
      const bool within = t.firstAlong() >= o.firstAlong() - cfg.max_gap_mm &&
                          t.lastAlong() <= o.lastAlong() + cfg.max_gap_mm && o.pts.size() > t.pts.size();
      // More generally, two tracks on one line that run side by side along (the closing one
      // the longer, or each reaching past the other, or overlapping by a strip where a clump on
      // the line widens one of them) are two views of that line, not two lines.
      const bool side_by_side = hi - lo > 0.0;
      if (on_line && (within || side_by_side)) return static_cast<int>(j);
      // One line has one width and one brightness: a scratch running into a flaw is not it.
      const double wt = t.recentWidth(), wo = o.recentWidth();
      const double at_ = t.recentAmplitude(), ao = o.recentAmplitude();
      if (wt > cfg.width_ratio * wo || wo > cfg.width_ratio * wt ||
          at_ > cfg.amplitude_ratio * ao || ao > cfg.amplitude_ratio * at_) {
        continue;
      }
      if (on_line) return static_cast<int>(j);
    }
    return -1;
  }

  /// Closes the open tracks that `closing` picks. Pieces first: every closing track that lies on
  /// another line joins it before any line is completed, so that a piece ending where its line
  /// ends (both closing together) is not left behind as a line of its own.
  template <typename Pred>
  void closeTracks(Pred closing, bool at_end) {
    for (size_t i = 0; i < open.size();) {
      const int partner = closing(open[i]) ? collinearPartner(open[i], i) : -1;
      if (partner >= 0) {
        open[static_cast<size_t>(partner)].absorb(open[i]);
        open.erase(open.begin() + static_cast<std::ptrdiff_t>(i));
      } else {
        ++i;
      }
    }
    for (size_t i = 0; i < open.size();) {
      if (closing(open[i])) {
        complete(open[i], at_end);
        open.erase(open.begin() + static_cast<std::ptrdiff_t>(i));
      } else {
        ++i;
      }
    }
  }
  void closeTracksBefore(double along) {
    closeTracks([&](const Track& t) { return along - std::max(t.lastAlong(), t.occluded_mm) > cfg.max_gap_mm; },
                false);
  }

  void trimHeld() {
    const double keep = cfg.max_gap_mm + cfg.descriptor.patchMm() + 6.0 * stripMm() + 5.0;
    const double frame_mm = cam.height_px * cam.mm_per_px_along;
    while (held.size() > 1 && held.front().base_mm + frame_mm < covered_until - keep) {
      held.pop_front();
    }
  }

  template <typename T>
  void processStrips(const cv::Mat& img, double base_mm, double shift_px, int k0, int k_end) {
    const int W = img.cols;
    const int g = bgGuardPx(), w = bgWindowPx();
    const int max_w_px = static_cast<int>(std::ceil(cfg.max_width_mm / cam.mm_per_px));
    // Columns worth looking at: the face, plus the edge margin and background windows.
    int c_lo = g + w + 1, c_hi = W - g - w - 2;
    if (faceKnown()) {
      const double a = toCol(cam.face_min_x2d_mm), b = toCol(cam.face_max_x2d_mm);
      const double pad = (cfg.edge_margin_mm + cfg.max_width_mm) / cam.mm_per_px;
      c_lo = std::max(c_lo, static_cast<int>(std::floor(std::min(a, b) - pad)));
      c_hi = std::min(c_hi, static_cast<int>(std::ceil(std::max(a, b) + pad)));
    }
    if (c_hi <= c_lo) return;
    profile.assign(static_cast<size_t>(W), 0.0);
    sums.assign(static_cast<size_t>(W), 0u);
    prefix.assign(static_cast<size_t>(W) + 1, 0.0);
    residual.assign(static_cast<size_t>(W), 0.0);
    const double tan_tol = std::tan(cfg.angle_tolerance_deg * kPi / 180.0);
    for (int s = k0; s < k_end; s += cfg.strip_rows) {
      const int s_end = std::min(k_end, s + cfg.strip_rows);
      const int nrows = s_end - s;
      // Integer column sums (vectorised; 256 rows of 16-bit data still fit in 32 bits).
      std::fill(sums.begin(), sums.end(), 0u);
      for (int k = s; k < s_end; ++k) {
        const T* row = img.ptr<T>(rowOf(k));
        std::uint32_t* acc = sums.data();
        for (int c = 0; c < W; ++c) acc[c] += row[c];
      }
      const double inv = 1.0 / nrows;
      for (int c = 0; c < W; ++c) {
        profile[static_cast<size_t>(c)] = sums[static_cast<size_t>(c)] * inv;
        prefix[static_cast<size_t>(c) + 1] = prefix[static_cast<size_t>(c)] + profile[static_cast<size_t>(c)];
      }
      scratch.clear();
      for (int c = c_lo; c <= c_hi; ++c) {
        const double left = (prefix[static_cast<size_t>(c - g)] - prefix[static_cast<size_t>(c - g - w)]) / w;
        const double right = (prefix[static_cast<size_t>(c + g + w + 1)] - prefix[static_cast<size_t>(c + g + 1)]) / w;
        const double r = profile[static_cast<size_t>(c)] - std::min(left, right);
        residual[static_cast<size_t>(c)] = r;
        if ((c & 1) == 0) scratch.push_back(r);  // every second column is plenty for the noise
      }
      const double med = medianOf(scratch);
      for (double& v : scratch) v = std::abs(v - med);
      double sigma = kMadToSigma * medianOf(scratch);
      if (!(sigma > 1e-6)) sigma = 1e-6;
      const double pixel_sigma = sigma * std::sqrt(static_cast<double>(nrows));
      const double thr = med + cfg.peak_threshold_sigma * sigma;
      const double along = base_mm + (s + 0.5 * (nrows - 1)) * cam.mm_per_px_along;
      const long strip_id = strip_counter++;

      closeTracksBefore(along);

      // Peaks: local maxima above threshold, with their half-maximum extent.
      std::vector<StripPeak> strip_peaks;
      int last_r = c_lo;  // the half-maximum run of the last peak ends here
      for (int c = c_lo + 1; c < c_hi; ++c) {
        if (residual[static_cast<size_t>(c)] <= thr || residual[static_cast<size_t>(c)] < residual[static_cast<size_t>(c - 1)] ||
            residual[static_cast<size_t>(c)] <= residual[static_cast<size_t>(c + 1)]) {
          continue;
        }
        // A maximum whose half-maximum run holds a higher one is a shoulder of that one (noise on
        // the flank of the indication's halo, say): the peak is the run's highest point. Climb
        // to it; a run that leads back to the last peak adds nothing.
        const int scan = c;
        double v = 0.0, half = 0.0;
        int l = c, r = c;
        for (int climb = 0; climb < 8; ++climb) {
          v = residual[static_cast<size_t>(c)];
          half = med + 0.5 * (v - med);
          l = c;
          r = c;
          while (l > c_lo && residual[static_cast<size_t>(l - 1)] > half && c - l <= 4 * max_w_px) --l;
          while (r < c_hi && residual[static_cast<size_t>(r + 1)] > half && r - c <= 4 * max_w_px) ++r;
          int top = c;
          for (int i = l; i <= r; ++i) {
            if (residual[static_cast<size_t>(i)] > residual[static_cast<size_t>(top)]) top = i;
          }
          if (top == c) break;
          c = top;
        }
        if (c <= last_r) {
          c = std::max(scan, r);
          continue;
        }
        last_r = r;
        // Sub-pixel half-maximum edges and the centroid above half.
        auto edge = [&](int inside, int outside) {
          const double a = residual[static_cast<size_t>(inside)], b = residual[static_cast<size_t>(outside)];
          return inside + (outside - inside) * (a - half) / std::max(1e-12, a - b);
        };
        const double le = l > c_lo ? edge(l, l - 1) : l - 0.5;
        const double re = r < c_hi ? edge(r, r + 1) : r + 0.5;
        double sw = 0, sxw = 0;
        for (int i = l; i <= r; ++i) {
          const double wgt = residual[static_cast<size_t>(i)] - half;
          sw += wgt;
          sxw += wgt * i;
        }
        StripPeak p;
        p.x_px = sw > 0 ? sxw / sw : c;
        p.row = rowOf(s) + (cam.rows_toward_tail ? 1.0 : -1.0) * 0.5 * (nrows - 1);
        p.along_mm = along;
        p.amplitude = v - med;
        p.snr = (v - med) / sigma;
        p.width_px = std::max(1.0, re - le);
        strip_peaks.push_back(p);
        c = std::max(scan, r);  // one peak per half-maximum run; the scan never goes back
      }

      // Link to open lines: strongest peaks first, nearest predicted line within tolerance.
      std::sort(strip_peaks.begin(), strip_peaks.end(),
                [](const StripPeak& a, const StripPeak& b) { return a.snr > b.snr; });
      std::vector<char> taken(open.size(), 0);
      const size_t n_open = open.size();
      for (const StripPeak& p : strip_peaks) {
        int best = -1;
        double best_d = kInf;
        const bool wide_peak = p.width_px * cam.mm_per_px > cfg.max_width_mm;
        for (size_t i = 0; i < n_open; ++i) {
          if (taken[i] || open[i].wide != wide_peak) continue;
          const Track& t = open[i];
          const double d_along = along - t.lastAlong();
          // A tilted object (a scratch) does not bridge gaps: what follows it is something else.
          if (t.pts.size() >= 2 && d_along > 1.5 * stripMm() &&
              std::abs(t.slopePxPerMm(false) * cam.mm_per_px) > tan_tol) {
            continue;
          }
          // The slope carries a line over a gap; the tolerance grows only over the first strips,
          // so a chain of noise peaks cannot wander across the face.
          const double tol = cfg.link_tolerance_mm / cam.mm_per_px +
                             tan_tol * std::min(d_along, 2.0 * stripMm()) / cam.mm_per_px +
                             0.5 * t.pts.back().width_px;
          if (t.pts.size() >= 3) {
            const double amp = t.recentAmplitude();
            const double wid = t.recentWidth();
            if (p.amplitude > cfg.amplitude_ratio * amp || p.amplitude * cfg.amplitude_ratio < amp ||
                p.width_px > cfg.width_ratio * wid || p.width_px * cfg.width_ratio < wid) {
              continue;  // a speck, clump or scratch crossing the line, not the line itself
            }
          }
          const double d = std::abs(p.x_px - shift_px - t.predict(along, tan_tol / cam.mm_per_px));
          if (d <= tol && d < best_d) {
            best = static_cast<int>(i);
            best_d = d;
          }
        }
        const TrackPoint tp{strip_id, p.along_mm, p.x_px - shift_px, p.amplitude, p.snr, p.width_px, pixel_sigma};
        if (best >= 0) {
          open[static_cast<size_t>(best)].add(tp);
          taken[static_cast<size_t>(best)] = 1;
        } else {
          Track t;
          t.wide = wide_peak;
          t.add(tp);
          t.open_at_start = along - stream_start <= stripMm();
          open.push_back(std::move(t));
        }
        peaks.push_back(p);
      }
      // A clump or glow lying over a line hides it: that stretch is not a gap in the line.
      for (const StripPeak& p : strip_peaks) {
        if (p.width_px * cam.mm_per_px <= cfg.max_width_mm) continue;
        for (size_t i = 0; i < n_open; ++i) {
          Track& t = open[i];
          if (t.wide || taken[i]) continue;
          const double x = t.predict(along, tan_tol / cam.mm_per_px);
          if (std::abs(x - (p.x_px - shift_px)) <= 0.5 * p.width_px) t.occluded_mm = along;
        }
      }
      covered_until = base_mm + (s_end - 0.5) * cam.mm_per_px_along;
    }
  }

  /// Lines established far enough behind the covered rows get their start and descriptor now,
  /// while the frames that hold them are still kept.
  void settleStarts() {
    const double need = 0.5 * patchSamples(cfg.descriptor) * cfg.descriptor.sample_mm +
                        2.0 * stripMm();
    for (Track& t : open) {
      if (!t.start_done && t.pts.size() >= 3 && covered_until - t.firstAlong() >= need) {
        finalizeStart(t);
      }
    }
  }
};

FlawDetector::FlawDetector(Face face, DetectionCameraConfig camera, DetectionConfig config)
    : impl_(std::make_unique<Impl>()) {
  impl_->face = face;
  impl_->cam = camera;
  impl_->cfg = config;
  std::ostringstream s;
  const std::string a = camera.validate(), b = config.validate();
  if (!a.empty()) s << a;
  if (!a.empty() && !b.empty()) s << "; ";
  if (!b.empty()) s << b;
  impl_->config_error = s.str();
}
FlawDetector::~FlawDetector() = default;
FlawDetector::FlawDetector(FlawDetector&&) noexcept = default;
FlawDetector& FlawDetector::operator=(FlawDetector&&) noexcept = default;

const std::string& FlawDetector::configError() const { return impl_->config_error; }

FrameReport FlawDetector::push(const cv::Mat& frame, std::int64_t encoder_count) {
  Impl& m = *impl_;
  FrameReport rep;
  rep.index = m.frame_index++;
  m.peaks.clear();
  auto finish_report = [&](FrameStatus st, const std::string& msg) {
    rep.status = st;
    rep.message = msg;
    m.reports.push_back(rep);
    return rep;
  };
  if (!m.config_error.empty()) return finish_report(FrameStatus::kInvalidConfig, m.config_error);
  if (m.finished) return finish_report(FrameStatus::kOutOfOrder, "frame pushed after finish()");
  if (frame.empty() || frame.channels() != 1 ||
      (frame.depth() != CV_8U && frame.depth() != CV_16U)) {
    return finish_report(FrameStatus::kWrongType,
                         "frame must be single-channel Mono8 or Mono16 (got " +
                             std::to_string(frame.channels()) + " channel(s), depth " +
                             std::to_string(frame.depth()) + ")");
  }
  if (frame.cols != m.cam.width_px || frame.rows != m.cam.height_px) {
    std::ostringstream s;
    s << "frame is " << frame.cols << " x " << frame.rows << ", the camera is configured for "
      << m.cam.width_px << " x " << m.cam.height_px;
    return finish_report(FrameStatus::kWrongSize, s.str());
  }
  if (m.last_count && encoder_count <= *m.last_count) {
    std::ostringstream s;
    s << "encoder count " << encoder_count << " is not after the previous frame's "
      << *m.last_count;
    return finish_report(FrameStatus::kOutOfOrder, s.str());
  }
  m.last_count = encoder_count;
  const double mpa = m.cam.mm_per_px_along;
  rep.row0_mm = static_cast<double>(encoder_count - m.cam.head_count) / m.cam.counts_per_mm;
  const double base = m.cam.rows_toward_tail ? rep.row0_mm
                                              : rep.row0_mm - (m.cam.height_px - 1) * mpa;
  int k0 = 0;
  if (std::isfinite(m.covered_until)) {
    k0 = std::max(0, static_cast<int>(std::ceil((m.covered_until - base) / mpa - 0.5 + 1e-9)));
  }
  int k_end = m.cam.height_px;
  if (m.cam.billet_length_mm > 0.0) {
    k_end = std::min(k_end, static_cast<int>(std::floor((m.cam.billet_length_mm - base) / mpa)) + 1);
  }
  rep.used_from_mm = base + k0 * mpa;
  rep.used_to_mm = base + (k_end - 1) * mpa;
  if (k_end <= 0) {
    return finish_report(FrameStatus::kBeyondTail, "frame lies entirely behind the billet's tail");
  }

  // Blank or saturated frames are blind: nothing in them can be trusted.
  const int sat = m.saturation(frame);
  int max_v = 0;
  std::size_t saturated = 0;
  if (frame.depth() == CV_8U) {
    blindStats<unsigned char>(frame, sat, max_v, saturated);
  } else {
    blindStats<std::uint16_t>(frame, sat, max_v, saturated);
  }
  const double full = frame.depth() == CV_8U ? 255.0 : static_cast<double>(sat);
  FrameStatus blind = FrameStatus::kOk;
  std::string blind_msg;
  if (max_v <= m.cfg.blank_max_fraction * full) {
    blind = FrameStatus::kBlank;
    blind_msg = "frame is blank (maximum grey level " + std::to_string(static_cast<int>(max_v)) + ")";
  } else if (static_cast<double>(saturated) >= m.cfg.saturated_fraction * frame.total()) {
    blind = FrameStatus::kSaturated;
    blind_msg = "frame is saturated";
  }
  // Rows between the last frame's and this one's that no frame showed: the trigger's pitch
  // longer than a frame's reach along, or frames lost on the way.
  if (std::isfinite(m.covered_until) && base - 0.5 * mpa > m.covered_until + 1e-6)
    m.gaps.push_back({m.covered_until, base - 0.5 * mpa});
  if (m.stream_start == kInf) m.stream_start = base + k0 * mpa;
  if (blind != FrameStatus::kOk) {
    for (Track& t : m.open) t.blind = true;
    m.covered_until = std::max(m.covered_until, base + (k_end - 0.5) * mpa);
    m.closeTracksBefore(m.covered_until);
    return finish_report(blind, blind_msg);
  }

  HeldFrame hf;
  hf.image = frame.clone();
  hf.base_mm = base;
  hf.index = rep.index;
  hf.shift_px = m.held.empty() ? 0.0 : m.held.back().shift_px;  // a frame with no new rows keeps the last shift
  m.held.push_back(std::move(hf));
  if (k0 < k_end) {
    HeldFrame& h = m.held.back();
    if (frame.depth() == CV_8U) {
      h.shift_px = m.trackEdges<unsigned char>(h.image);
      m.processStrips<unsigned char>(h.image, base, h.shift_px, k0, k_end);
    } else {
      h.shift_px = m.trackEdges<std::uint16_t>(h.image);
      m.processStrips<std::uint16_t>(h.image, base, h.shift_px, k0, k_end);
    }
  }
  m.settleStarts();
  m.trimHeld();
  if (k0 < k_end) {
    rep.edge_lo_px = m.frame_edge_lo;
    rep.edge_hi_px = m.frame_edge_hi;
  }
  return finish_report(FrameStatus::kOk, {});
}

void FlawDetector::setBilletLength(double length_mm) {
  Impl& m = *impl_;
  if (!(length_mm > 0.0) || !std::isfinite(length_mm)) return;
  m.cam.billet_length_mm = length_mm;
  // Lines completed but not yet taken: the same rules as for those completed from now on.
  std::vector<DetectedFlaw> keep;
  for (DetectedFlaw& f : m.done) {
    if (f.start_mm >= length_mm) {
      m.rejected_lines.push_back({RejectReason::kBeyondTail, f.x2d_mm, f.start_mm, f.length_mm, f.width_mm, f.slope, f.score});
      continue;
    }
    f.length_mm = std::min(f.length_mm, length_mm - f.start_mm);
    keep.push_back(std::move(f));
  }
  m.done.swap(keep);
}

void FlawDetector::finish() {
  Impl& m = *impl_;
  if (m.finished) return;
  m.finished = true;
  m.closeTracks([](const Track&) { return true; }, true);
  // Nothing reads a frame once the lines are completed; a train of billets would otherwise keep
  // a few full frames per face of every billet it has seen.
  std::deque<HeldFrame>().swap(m.held);
}

std::vector<DetectedFlaw> FlawDetector::takeFlaws() {
  std::vector<DetectedFlaw> out;
  out.swap(impl_->done);
  std::sort(out.begin(), out.end(),
            [](const DetectedFlaw& a, const DetectedFlaw& b) { return a.start_mm < b.start_mm; });
  for (DetectedFlaw& f : out) f.id = impl_->next_id++;
  return out;
}

const std::vector<RejectedLine>& FlawDetector::rejected() const { return impl_->rejected_lines; }
const std::vector<StripPeak>& FlawDetector::lastPeaks() const { return impl_->peaks; }
const std::vector<FrameReport>& FlawDetector::frames() const { return impl_->reports; }
FlawDetector::Coverage FlawDetector::coverage() const {
  Coverage c;
  if (impl_->stream_start != kInf) c.from_mm = impl_->stream_start;
  if (std::isfinite(impl_->covered_until)) c.to_mm = impl_->covered_until;
  c.gaps_mm = impl_->gaps;
  return c;
}
double FlawDetector::x2dOf(double column) const { return impl_->toX2d(column); }
double FlawDetector::columnOf(double x2d_mm) const { return impl_->toCol(x2d_mm); }

}  // namespace billetmark::pipeline
