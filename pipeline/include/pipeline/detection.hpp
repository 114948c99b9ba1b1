#pragma once
// 2D flaw detection on magnetic-particle (MT) images (Section 4.1): one face's camera, a stream
// of Mono8/Mono16 frames, each with the encoder count latched at exposure. Under UV light a flaw
// is a thin bright line parallel to travel, possibly broken into dashes; the detector finds such
// lines, stitches them across frames by encoder position and rejects the rest of what MT images
// contain (glow along corners, scratches, particle clumps, saturated specks), saying why.
//
// Image convention: rows run along travel, columns across the face. Row r of a frame lies
// r * mm_per_px_along behind that frame's row 0 (toward the billet's tail) unless
// rows_toward_tail is false; column c is x_2d = (c - x_origin_px) * mm_per_px, or
// (x_origin_px - c) * mm_per_px with flip_columns (the other mounting).
//
// Positions along the billet are in mm behind the head: the encoder count at exposure, minus the
// count latched when the head crossed row 0, over counts_per_mm.

#include <opencv2/core.hpp>

#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/descriptor.hpp"
#include "pipeline/geometry.hpp"

namespace billetmark::pipeline {

/// One face camera's geometry and the stream's encoder arithmetic.
struct DetectionCameraConfig {
  int width_px = 1936;               ///< frame width every frame must have
  int height_px = 1216;              ///< frame height every frame must have
  double mm_per_px = 0.1;            ///< across the face (columns), mm per pixel
  double mm_per_px_along = 0.1;      ///< along travel (rows), mm per pixel
  double x_origin_px = 0.0;          ///< column where x_2d = 0 (the face's reference edge)
  bool flip_columns = false;         ///< x_2d grows toward lower columns (other mounting)
  bool rows_toward_tail = true;      ///< row r lies r rows behind row 0 (false: ahead of it)
  double counts_per_mm = 1.0;        ///< encoder counts per mm of travel
  std::int64_t head_count = 0;       ///< encoder count when the head was at row 0
  /// The face on x_2d (mm): peaks nearer than edge_margin_mm to either end are corner glow. Set
  /// both to the face's extent in this camera's x_2d; face_max <= face_min disables the test.
  double face_min_x2d_mm = 0.0;
  double face_max_x2d_mm = 140.0;
  double billet_length_mm = 0.0;     ///< 0 = unknown; else rows past the tail are ignored
  int saturation_level = 0;          ///< grey level counted as saturated; 0 = the type's maximum

  std::string validate() const;      ///< empty when valid, else what is wrong, naming the field
};

/// Every threshold of the detector. Distances in mm on the face, contrasts in units of the
/// background's noise.
struct DetectionConfig {
  int strip_rows = 16;                 ///< rows averaged into one column profile
  double background_window_mm = 3.0;   ///< width of each side window for the local background
  double background_guard_mm = 1.5;    ///< gap between the line and its side windows
  double peak_threshold_sigma = 4.5;   ///< a strip peak must exceed this many strip-noise sigmas
  double max_width_mm = 3.0;           ///< wider indications are clumps or corner glow
  double min_length_mm = 40.0;         ///< shorter lines are scratches or specks
  double angle_tolerance_deg = 5.0;    ///< lines tilted more than this from travel are scratches
  double max_gap_mm = 15.0;            ///< gaps between dashes bridged up to this length
  double min_fill = 0.35;              ///< share of a line's strips that must carry a peak
  double min_contrast_sigma = 2.0;     ///< a line's mean contrast over the pixel noise, at least
  double edge_margin_mm = kSharpEdgeMarginMm;  ///< lines nearer the face's ends are corner glow
  double link_tolerance_mm = 0.5;      ///< lateral jitter allowed between consecutive strips
  double amplitude_ratio = 3.0;        ///< a peak this much brighter or dimmer than a line's
                                       ///< recent peaks is another object crossing it
  double width_ratio = 2.0;            ///< likewise for a peak this much wider or narrower
  double blank_max_fraction = 0.02;    ///< a frame whose maximum is below this share of full
                                       ///< scale is blank (lights off, lens cap)
  double saturated_fraction = 0.5;     ///< a frame with this share of saturated pixels is blind
  bool track_face_edges = false;       ///< x_2d from the face's centre as seen (midway between
                                       ///< the glow of its corners) instead of from the
                                       ///< calibrated x_origin_px; the scale stays calibrated
  double edge_search_mm = 25.0;        ///< the glow is looked for this far around each edge (a
                                       ///< billet rolled by 5 degrees in the V-groove shows its
                                       ///< face about 12 mm off)
  double edge_pair_tolerance_mm = 3.0; ///< the two edges' glow lie one face width apart, within
                                       ///< this (foreshortening of a rolled face, perspective)
  double edge_step_tolerance_mm = 0.5; ///< a pair further than edge_pair_tolerance_mm from where
                                       ///< the edges were is a step of the billet (taken at
                                       ///< once) when its width is theirs within this
  double edge_step_balance = 0.5;      ///< ... or when it moved both edges the same way, the
                                       ///< lesser move beyond edge_step_tolerance_mm and at
                                       ///< least this share of the greater (a billet rolled
                                       ///< across moves both by about as much; a misread pair
                                       ///< leaves one edge where it was); 1: only equal moves,
                                       ///< 0: any two of one sign beyond the step tolerance
  double edge_peak_ratio = 1.3;        ///< a corner's glow is a distinct peak: this many times the
                                       ///< mean level within half the search distance of it
  double edge_single_band_near_mm = 2.0;  ///< one edge in view (its partner past the border) must
  double edge_single_band_far_mm = 5.0;   ///< have the face on its inner side: the mean level this
                                          ///< near to this far from it, inside ...
  double edge_single_face_ratio = 1.5;    ///< ... this many times the level outside (background
                                          ///< behind the billet darker than the face)
  double edge_glow_inset_mm = 0.0;     ///< where the glow is looked for: this far inside the
                                       ///< sharp edge (a rounded corner: about (1 - 1/sqrt 2) r)
  bool compute_descriptors = true;     ///< D_2d at each flaw start (Eq. 2)
  DescriptorConfig descriptor;         ///< the descriptor computed at the flaw start

  /// Sets edge_margin_mm and edge_glow_inset_mm for a billet whose corners are rounded with
  /// radius_mm: the glow along a rounded corner reaches onto the face by the radius beyond a
  /// sharp corner's margin (kSharpEdgeMarginMm), and it is brightest (1 - 1/sqrt 2) r inside the
  /// sharp edge, where the corner faces the light at 45 degrees.
  void setCornerRadius(double radius_mm);
  static constexpr double kSharpEdgeMarginMm = 2.5;

  std::string validate() const;        ///< empty when valid, else what is wrong, naming the field
};

/// Why a candidate line was not reported as a flaw.
enum class RejectReason {
  kTooShort,    ///< shorter than min_length_mm: scratch, speck, clump
  kTooWide,     ///< wider than max_width_mm: clump, corner glow
  kTooTilted,   ///< more than angle_tolerance_deg from the travel direction: scratch
  kAtFaceEdge,  ///< within edge_margin_mm of the face's ends: corner glow
  kLowContrast, ///< mean contrast under min_contrast_sigma
  kSparse,      ///< too few strips carry a peak (noise chained by chance)
  kBeyondTail,  ///< starts at or past the billet's tail (setBilletLength): the gap or the next billet
};
const char* toString(RejectReason r);

/// A reported flaw.
struct DetectedFlaw {
  int id = 0;                 ///< in order of the start position
  Face face = Face::kA;
  double x2d_mm = 0.0;        ///< across the face, at the start (mean over the line)
  double start_mm = 0.0;      ///< behind the head
  double length_mm = 0.0;
  double width_mm = 0.0;      ///< full width at half maximum
  double score = 0.0;         ///< mean strip signal-to-noise ratio of the line
  double contrast_sigma = 0.0;///< mean contrast over the pixel noise of the background
  double slope = 0.0;         ///< dx/dy of the line (tangent of its angle to travel)
  bool open_at_start = false; ///< starts where the stream starts: may begin before it
  bool open_at_end = false;   ///< still running when the stream ended (runs off the billet)
  bool crosses_blind_frame = false;  ///< a blank or saturated frame interrupted it
  std::optional<Descriptor> descriptor;  ///< D_2d at the start; empty when not computable
  std::string descriptor_note;           ///< why no descriptor, when empty
};

/// A candidate that was rejected, kept for overlays and audits.
struct RejectedLine {
  RejectReason reason = RejectReason::kTooShort;
  double x2d_mm = 0.0;
  double start_mm = 0.0;
  double length_mm = 0.0;
  double width_mm = 0.0;
  double slope = 0.0;
  double score = 0.0;
};

/// What happened to one frame.
enum class FrameStatus {
  kOk,
  kInvalidConfig, ///< the detector's configuration is invalid (configError())
  kWrongSize,     ///< not width_px x height_px
  kWrongType,     ///< not single-channel 8 or 16 bit
  kOutOfOrder,    ///< encoder count not after the previous frame's
  kBlank,         ///< all (nearly) black
  kSaturated,     ///< mostly saturated
  kBeyondTail,    ///< entirely behind the billet's tail
};
const char* toString(FrameStatus s);

struct FrameReport {
  int index = 0;                ///< in the order pushed
  FrameStatus status = FrameStatus::kOk;
  std::string message;          ///< details when status != kOk
  double row0_mm = 0.0;         ///< position of the frame's row 0 behind the head
  double used_from_mm = 0.0;    ///< rows from here on were new (not seen in an earlier frame)
  double used_to_mm = 0.0;
  /// The face's edges as this frame shows them: the columns of its own pair of corner glow
  /// (sub-pixel, low and high column), NaN when the pair was not found, was taken for a misread
  /// edge (a jump from the running medians beyond the pair tolerance) or edges are not tracked.
  double edge_lo_px = std::numeric_limits<double>::quiet_NaN();
  double edge_hi_px = std::numeric_limits<double>::quiet_NaN();
};

/// A peak found in one strip; also drawn in overlays.
struct StripPeak {
  double x_px = 0.0;        ///< column, sub-pixel
  double row = 0.0;         ///< centre row of the strip within its frame
  double along_mm = 0.0;    ///< strip centre behind the head
  double amplitude = 0.0;   ///< above the local background, grey levels
  double snr = 0.0;         ///< amplitude over the strip noise
  double width_px = 0.0;    ///< full width at half maximum
};

/// Streaming detector for one face. Push frames in exposure order, then finish().
class FlawDetector {
 public:
  FlawDetector(Face face, DetectionCameraConfig camera, DetectionConfig config = {});
  ~FlawDetector();
  FlawDetector(FlawDetector&&) noexcept;
  FlawDetector& operator=(FlawDetector&&) noexcept;
  FlawDetector(const FlawDetector&) = delete;
  FlawDetector& operator=(const FlawDetector&) = delete;

  /// Empty when the configs are valid; otherwise push() refuses every frame with this text.
  const std::string& configError() const;

  /// Processes one frame. The detector keeps a copy of the last few frames (for the start and end
  /// of lines and the descriptors), so the caller may reuse its buffer. Lines that ended in it are
  /// completed and reported by takeFlaws().
  FrameReport push(const cv::Mat& frame, std::int64_t encoder_count);

  /// The billet's length, once its tail is known (the detection photo-eye): rows past it are
  /// not searched from the next frame on; a line starting at or past it, completed now or later,
  /// is rejected (kBeyondTail), and one running past it ends there. A frame pushed before the
  /// tail was known may show what lies behind it: the tail's end face seen obliquely, the gap,
  /// the next billet's head. Ignored unless > 0.
  void setBilletLength(double length_mm);
  /// Ends the stream: open lines are completed (flagged open_at_end when still running).
  void finish();

  /// Flaws completed since the last call, in order of start.
  std::vector<DetectedFlaw> takeFlaws();
  /// Every rejected candidate so far.
  const std::vector<RejectedLine>& rejected() const;
  /// The strip peaks of the most recent frame (for overlays).
  const std::vector<StripPeak>& lastPeaks() const;
  /// Per-frame reports so far.
  const std::vector<FrameReport>& frames() const;
  /// The stretch of the billet the frames so far have shown, along from its head (mm): from the
  /// first row of the first frame to the last row processed (both infinite before any frame),
  /// and the stretches within it between frames that no frame showed.
  struct Coverage {
    double from_mm = std::numeric_limits<double>::infinity();
    double to_mm = -std::numeric_limits<double>::infinity();
    /// Stretches between two frames that neither showed (from, to), mm along.
    std::vector<std::pair<double, double>> gaps_mm;
  };
  Coverage coverage() const;

  /// x_2d of a column and back, under this camera's mounting.
  double x2dOf(double column) const;
  double columnOf(double x2d_mm) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace billetmark::pipeline
