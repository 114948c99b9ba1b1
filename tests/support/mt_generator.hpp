#pragma once
// Procedural magnetic-particle (MT) frames of one billet face for tests and benchmarks of the
// 2D detector, with exact truth; and a procedural face texture seen both by a square UV view and
// by an oblique 3D-camera view, for the descriptor tests.
//
// Frame layout: rows along travel (row r of frame k lies k * step_mm + r * mm_per_px behind the
// head), columns across the face, x_2d = (c - x_origin_px) * mm_per_px; the face spans x_2d in
// [0, face_width_mm]; beyond it lies the dark background past the billet's corners.
//
// What a frame holds, each switchable: UV background fluorescence with a faint steel texture,
// uneven illumination (slow field over the billet), vignetting (fixed in the frame), corner glow
// along both face edges, flaws (bright thin lines, optionally dashed and slightly tilted), short
// scratches at random angles, particle clumps, saturated specks, shot and read noise.

#include <opencv2/core.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace billetmark::testing {

struct MtFlaw {
  double x2d_mm = 70.0;        ///< across the face at the start
  double start_mm = 100.0;     ///< behind the head
  double length_mm = 200.0;
  double width_mm = 1.0;
  double contrast_sigma = 6.0; ///< peak brightness above background, in read-noise sigmas
  double slope = 0.0;          ///< dx/dy (mm across per mm along)
  double dash_period_mm = 0.0; ///< 0 = continuous
  double dash_duty = 1.0;      ///< lit share of each period
};

struct MtClutter {
  int scratches = 0;           ///< short lines at random angles
  int clumps = 0;              ///< particle clumps (blobs)
  int specks = 0;              ///< saturated specks
};

struct MtStreamConfig {
  int width = 1936;
  int height = 1216;
  bool mono16 = false;             ///< 12-bit data in Mono16 instead of Mono8
  double mm_per_px = 0.1;
  double x_origin_px = 268.0;      ///< column of x_2d = 0
  double face_width_mm = 140.0;
  double billet_length_mm = 1500.0;
  double step_mm = 100.0;          ///< trigger spacing; frames overlap when < height * mm_per_px
  double counts_per_mm = 2.0;      ///< encoder resolution (latched counts are floored)
  double first_row0_mm = 0.0;      ///< row 0 of the first frame, behind the head

  double background = 40.0;        ///< mean UV background on the face, grey levels (8-bit scale)
  double off_face = 12.0;          ///< beyond the corners
  double read_noise = 3.0;         ///< sigma, grey levels
  bool shot_noise = true;          ///< Poisson-like noise growing with sqrt(level)
  double texture_amplitude = 2.0;  ///< faint steel texture, grey levels
  bool uneven_illumination = true; ///< +-25% slow field over the billet
  bool vignetting = true;          ///< 30% fall-off to the frame's corners
  bool corner_glow = true;         ///< glow band along both face edges
  double glow_amplitude = 60.0;
  double glow_sigma_mm = 1.2;
  double psf_sigma_px = 0.8;       ///< optics blur of lines

  std::vector<MtFlaw> flaws;
  MtClutter clutter;
  std::uint64_t seed = 1;
};

/// One frame and the encoder count latched with it.
struct MtFrame {
  cv::Mat image;
  std::int64_t encoder_count = 0;
  double row0_mm = 0.0;            ///< the true position of row 0 (the count is floored)
};

/// Frames from the head to the tail, in order.
std::vector<MtFrame> generateMtStream(const MtStreamConfig& config);
/// Frame k only (what generateMtStream's k-th frame is).
MtFrame generateMtFrame(const MtStreamConfig& config, int k);
int mtFrameCount(const MtStreamConfig& config);

/// Random flaws for accuracy sweeps: `count` flaws 50-500 mm long on a billet, non-overlapping
/// in x (>= 10 mm apart where they overlap along), contrast from `min_contrast_sigma` up.
std::vector<MtFlaw> randomFlaws(int count, double billet_length_mm, double face_width_mm,
                                double min_contrast_sigma, std::uint64_t seed);

// ---- Descriptor pairs -----------------------------------------------------------------------

/// A procedural steel texture on the face (mill scale + grinding marks), deterministic per seed,
/// value roughly in [-1, 1], as a function of face coordinates in mm.
double faceTexture(double across_mm, double along_mm, std::uint64_t seed);

/// Square UV view (2D camera) of a patch: the texture faint, the flaw's particle line bright,
/// starting at (start_across, start_along) and running toward +along.
struct UvViewConfig {
  double mm_per_px = 0.1;
  double background = 40.0, texture = 12.0, line = 90.0, line_width_mm = 1.0;
  double noise = 2.0;
  std::uint64_t seed = 7;
};
/// A cols x rows Mono8 image centred on the flaw start; pixel (c, r) sees face point
/// (start_across + (c - (cols-1)/2) * mm_per_px, start_along + (r - (rows-1)/2) * mm_per_px).
cv::Mat renderUvView(double start_across_mm, double start_along_mm, int cols, int rows,
                     const UvViewConfig& cfg, std::uint64_t texture_seed);

/// The oblique 3D-camera view of the same face after cleaning, under the camera's own light:
/// texture, a faint dark crack (no particles), lighting gain/offset/gamma, noise; the face is
/// rotated in its plane by `rotation_deg` and scaled by `scale` about the flaw start relative to
/// the 2D view (what the descriptor must survive).
struct ObliqueViewConfig {
  double fx_px = 1400.0, fy_px = 1400.0;
  int width = 640, height = 480;
  double camera_distance_m = 0.6;  ///< along the optical axis to the flaw start
  double tilt_deg = 45.0;          ///< face normal vs optical axis
  double gain = 1.0, offset = 0.0, gamma = 1.0;
  double base = 110.0, texture = 40.0, crack = 25.0, crack_width_mm = 0.4;
  double noise = 2.0;
  double rotation_deg = 0.0;
  double scale = 1.0;
  std::uint64_t seed = 11;
};
struct ObliqueView {
  cv::Mat intensity;                  ///< Mono8
  Eigen::Vector3d start_cam_m;        ///< the true flaw start, camera frame
  Eigen::Vector3d axis_across;        ///< face axes in the camera frame (unit)
  Eigen::Vector3d axis_along;
  double fx_px, fy_px, cx_px, cy_px;
};
ObliqueView renderObliqueView(double start_across_mm, double start_along_mm,
                              const ObliqueViewConfig& cfg, std::uint64_t texture_seed);

}  // namespace billetmark::testing
