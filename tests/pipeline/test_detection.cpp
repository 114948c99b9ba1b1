// 2D flaw detection on generated MT frames: geometry, stitching, the false indications it must
// reject, mountings, bad input, and the accuracy figures of the issue over many flaws.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "mt_generator.hpp"
#include "pipeline/detection.hpp"

namespace bm = billetmark;
using bm::pipeline::DetectedFlaw;
using bm::pipeline::DetectionCameraConfig;
using bm::pipeline::DetectionConfig;
using bm::pipeline::Face;
using bm::pipeline::FlawDetector;
using bm::pipeline::FrameStatus;
using bm::pipeline::RejectReason;
using bm::testing::MtFlaw;
using bm::testing::MtStreamConfig;

namespace {

DetectionCameraConfig cameraFor(const MtStreamConfig& s) {
  DetectionCameraConfig c;
  c.width_px = s.width;
  c.height_px = s.height;
  c.mm_per_px = s.mm_per_px;
  c.mm_per_px_along = s.mm_per_px;
  c.x_origin_px = s.x_origin_px;
  c.counts_per_mm = s.counts_per_mm;
  c.face_min_x2d_mm = 0.0;
  c.face_max_x2d_mm = s.face_width_mm;
  c.billet_length_mm = s.billet_length_mm;
  if (s.mono16) c.saturation_level = 4095;
  return c;
}

struct StreamRun {
  std::vector<DetectedFlaw> flaws;
  std::vector<bm::pipeline::RejectedLine> rejected;
  std::vector<bm::pipeline::FrameReport> frames;
};

StreamRun detect(const MtStreamConfig& s, DetectionConfig cfg = {}, DetectionCameraConfig cam = {},
           bool custom_cam = false) {
  FlawDetector d(Face::kA, custom_cam ? cam : cameraFor(s), cfg);
  StreamRun r;
  const int n = bm::testing::mtFrameCount(s);
  for (int k = 0; k < n; ++k) {
    const auto f = bm::testing::generateMtFrame(s, k);
    d.push(f.image, f.encoder_count);
    for (auto& x : d.takeFlaws()) r.flaws.push_back(std::move(x));
  }
  d.finish();
  for (auto& x : d.takeFlaws()) r.flaws.push_back(std::move(x));
  r.rejected = d.rejected();
  r.frames = d.frames();
  return r;
}

/// Truth flaw i matched by detection j when x agrees within 2 mm and they overlap along.
int matchOf(const MtFlaw& t, const std::vector<DetectedFlaw>& found) {
  for (size_t j = 0; j < found.size(); ++j) {
    const DetectedFlaw& f = found[j];
    const bool overlap = f.start_mm < t.start_mm + t.length_mm && t.start_mm < f.start_mm + f.length_mm;
    if (overlap && std::abs(f.x2d_mm - t.x2d_mm) < 2.0) return static_cast<int>(j);
  }
  return -1;
}

MtStreamConfig oneFlaw(double length_mm = 220.0) {
  MtStreamConfig s;
  s.billet_length_mm = 600.0;
  MtFlaw f;
  f.x2d_mm = 63.0;
  f.start_mm = 137.3;
  f.length_mm = length_mm;
  f.width_mm = 1.0;
  f.contrast_sigma = 5.0;
  s.flaws = {f};
  return s;
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(std::min<double>(v.size() - 1, std::floor(q * (v.size() - 1) + 0.5)))];
}

}  // namespace

TEST(Detection, FindsOneFlawWithItsGeometry) {
  const MtStreamConfig s = oneFlaw();
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  const DetectedFlaw& f = r.flaws[0];
  const MtFlaw& t = s.flaws[0];
  EXPECT_EQ(f.face, Face::kA);
  EXPECT_NEAR(f.x2d_mm, t.x2d_mm, 0.15);
  EXPECT_NEAR(f.start_mm, t.start_mm, 1.0 + 1.0 / s.counts_per_mm);
  EXPECT_NEAR(f.length_mm, t.length_mm, 2.0);
  EXPECT_NEAR(f.width_mm, t.width_mm, 0.4);
  EXPECT_GT(f.score, 4.5);
  EXPECT_FALSE(f.open_at_start);
  EXPECT_FALSE(f.open_at_end);
  ASSERT_TRUE(f.descriptor.has_value()) << f.descriptor_note;
  EXPECT_EQ(f.descriptor->values.size(), 32u);
}

TEST(Detection, StitchesAFlawAcrossFramesWithAndWithoutOverlap) {
  for (double step : {60.0, 121.6, 100.0}) {
    MtStreamConfig s = oneFlaw(480.0);
    s.billet_length_mm = 800.0;
    s.step_mm = step;
    const StreamRun r = detect(s);
    ASSERT_EQ(r.flaws.size(), 1u) << "step " << step;
    EXPECT_NEAR(r.flaws[0].length_mm, 480.0, 2.0) << "step " << step;
    EXPECT_NEAR(r.flaws[0].start_mm, s.flaws[0].start_mm, 1.5) << "step " << step;
  }
}

// D_2d at a start near the seam of two frames: from the frame that holds the whole patch where
// one does, put together row by row where none does (frames overlapping by less than the patch,
// the rows from the other frame scaled to the start's). Either way it must be as close to D_2d of
// the same start in a densely triggered stream (each patch well inside a frame) as two such
// streams' D_2d are to each other: each frame has its own noise, so they are never equal.
TEST(Detection, DescriptorAtAFrameSeamIsAsGoodAsInsideAFrame) {
  auto stream = [](double start_mm, double step_mm) {
    MtStreamConfig s = oneFlaw(150.0);
    s.flaws[0].start_mm = start_mm;
    s.step_mm = step_mm;
    s.read_noise = 0.3;  // a tenth of the default, the line as bright against it as by default
    s.shot_noise = false;
    s.flaws[0].contrast_sigma = 50.0;
    // This generator's texture is faint (2 grey levels) beside its vignetting's gradient near a
    // frame's ends, so the frames' own vignetting would decide D_2d here: off.
    s.vignetting = false;
    return s;
  };
  auto d2d = [](const MtStreamConfig& s) {
    const StreamRun r = detect(s);
    EXPECT_EQ(r.flaws.size(), 1u) << "step " << s.step_mm << " start " << s.flaws[0].start_mm;
    if (r.flaws.size() != 1u) return bm::pipeline::Descriptor{};
    EXPECT_NEAR(r.flaws[0].start_mm, s.flaws[0].start_mm, 0.6);
    EXPECT_TRUE(r.flaws[0].descriptor.has_value()) << r.flaws[0].descriptor_note;
    return r.flaws[0].descriptor.value_or(bm::pipeline::Descriptor{});
  };
  const double half_patch_mm = 0.5 * bm::pipeline::patchSamples(DetectionConfig{}.descriptor) *
                               DetectionConfig{}.descriptor.sample_mm;
  // Frame k holds [k * step, k * step + frame_mm] (121.6 mm). Step 100: a 21.6 mm overlap, more
  // than the patch; step 110: 11.6 mm, less.
  const double frame_mm = MtStreamConfig{}.height * MtStreamConfig{}.mm_per_px;
  ASSERT_LT(2.0 * half_patch_mm, frame_mm - 100.0);
  ASSERT_GT(2.0 * half_patch_mm, frame_mm - 110.0);
  double seam_sum = 0.0, dense_sum = 0.0;
  int n = 0;
  for (const double step : {100.0, 110.0}) {
    for (const double off : {-6.0, 1.0, 5.0, 9.0, 15.0}) {
      const double start = 2 * step + off;
      const auto seam = d2d(stream(start, step));
      const auto dense = d2d(stream(start, 25.0));
      const auto dense2 = d2d(stream(start, 35.0));
      if (::testing::Test::HasFailure()) return;
      const double d_seam = bm::pipeline::descriptorDistance(seam, dense);
      const double d_dense = bm::pipeline::descriptorDistance(dense2, dense);
      EXPECT_LT(d_seam, 2.0 * d_dense + 0.1) << "step " << step << " start " << start;
      seam_sum += d_seam;
      dense_sum += d_dense;
      ++n;
    }
  }
  std::printf("mean distance to the dense stream's D_2d: at a seam %.3f, another dense stream %.3f\n",
              seam_sum / n, dense_sum / n);
  EXPECT_LT(seam_sum / n, 1.3 * dense_sum / n);
}

TEST(Detection, BridgesDashesIntoOneFlaw) {
  MtStreamConfig s = oneFlaw(300.0);
  s.flaws[0].dash_period_mm = 16.0;
  s.flaws[0].dash_duty = 0.55;  // 7.2 mm gaps
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  // The last dash ends where the line's last lit period ends.
  const double lit_end = s.flaws[0].start_mm + 18 * 16.0 + 0.55 * 16.0;
  EXPECT_NEAR(r.flaws[0].start_mm, s.flaws[0].start_mm, 1.5);
  EXPECT_NEAR(r.flaws[0].start_mm + r.flaws[0].length_mm, lit_end, 2.0);
}

TEST(Detection, DashGapsLongerThanTheBridgeSplitTheLine) {
  MtStreamConfig s = oneFlaw(300.0);
  s.flaws[0].dash_period_mm = 100.0;
  s.flaws[0].dash_duty = 0.6;  // 60 mm dashes, 40 mm gaps
  DetectionConfig cfg;
  cfg.max_gap_mm = 15.0;
  const StreamRun r = detect(s, cfg);
  EXPECT_EQ(r.flaws.size(), 3u);
}

TEST(Detection, RejectsClutterAndSaysWhy) {
  MtStreamConfig s;
  s.billet_length_mm = 1200.0;
  s.clutter.scratches = 40;
  s.clutter.clumps = 25;
  s.clutter.specks = 30;
  const StreamRun r = detect(s);
  EXPECT_TRUE(r.flaws.empty()) << r.flaws.size() << " false flaws, first at x "
                               << (r.flaws.empty() ? 0.0 : r.flaws[0].x2d_mm) << " start "
                               << (r.flaws.empty() ? 0.0 : r.flaws[0].start_mm);
  auto count = [&](RejectReason why) {
    return std::count_if(r.rejected.begin(), r.rejected.end(),
                         [&](const auto& x) { return x.reason == why; });
  };
  EXPECT_GE(count(RejectReason::kAtFaceEdge), 2) << "corner glow along both edges";
  EXPECT_GT(count(RejectReason::kTooShort) + count(RejectReason::kTooTilted), 10) << "scratches";
  EXPECT_GT(count(RejectReason::kTooWide), 5) << "clumps";
}

TEST(Detection, FlawNextToClutterIsStillFound) {
  MtStreamConfig s = oneFlaw(250.0);
  s.flaws[0].contrast_sigma = 3.0;
  s.clutter.scratches = 30;
  s.clutter.clumps = 20;
  s.clutter.specks = 20;
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  EXPECT_NEAR(r.flaws[0].x2d_mm, 63.0, 0.3);
}

TEST(Detection, Mono16FramesGiveTheSameFlaw) {
  MtStreamConfig s = oneFlaw();
  s.mono16 = true;
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  EXPECT_NEAR(r.flaws[0].x2d_mm, 63.0, 0.15);
  EXPECT_NEAR(r.flaws[0].length_mm, 220.0, 2.0);
}

TEST(Detection, FlippedMountingMirrorsXAndRowOrderIsHonoured) {
  MtStreamConfig s = oneFlaw();
  // The same frames seen by a camera mounted the other way round: flip them and say so.
  DetectionCameraConfig cam = cameraFor(s);
  cam.flip_columns = true;
  cam.x_origin_px = s.width - 1 - s.x_origin_px;
  cam.rows_toward_tail = false;
  FlawDetector d(Face::kB, cam);
  const int n = bm::testing::mtFrameCount(s);
  for (int k = 0; k < n; ++k) {
    auto f = bm::testing::generateMtFrame(s, k);
    cv::Mat flipped;
    cv::flip(f.image, flipped, -1);  // both axes
    // Row 0 of the flipped frame is the generator's last row.
    const auto count = f.encoder_count + static_cast<std::int64_t>(std::lround(
                                             (s.height - 1) * s.mm_per_px * s.counts_per_mm));
    EXPECT_EQ(d.push(flipped, count).status, FrameStatus::kOk);
  }
  d.finish();
  const auto flaws = d.takeFlaws();
  ASSERT_EQ(flaws.size(), 1u);
  EXPECT_EQ(flaws[0].face, Face::kB);
  EXPECT_NEAR(flaws[0].x2d_mm, 63.0, 0.15);
  EXPECT_NEAR(flaws[0].start_mm, 137.3, 1.5);
  EXPECT_NEAR(flaws[0].length_mm, 220.0, 2.0);
}

TEST(Detection, FaceEdgesFollowABilletShiftedAcrossWithABrightFlawBesideAnEdge) {
  // The billet lies 12 mm off where the camera was calibrated (a section rolled by about 5
  // degrees in the V-groove shows its face that far off). x_2d is measured from the face's
  // centre between the corners' glow; a flaw three times as bright as the glow 12 mm inside one
  // edge must not be taken for that edge's glow.
  MtStreamConfig s = oneFlaw();
  MtFlaw bright;
  bright.x2d_mm = 12.0;
  bright.start_mm = 40.0;
  bright.length_mm = 520.0;
  bright.width_mm = 1.2;
  bright.contrast_sigma = 60.0;  // 180 grey levels above the face, the glow is 60
  s.flaws.push_back(bright);
  const DetectionCameraConfig cam = cameraFor(s);  // calibrated where the face was
  s.x_origin_px += 120.0;                          // the face drawn 12 mm further on
  DetectionConfig tracked;
  tracked.track_face_edges = true;
  const StreamRun r = detect(s, tracked, cam, true);
  ASSERT_EQ(r.flaws.size(), 2u);
  for (const MtFlaw& t : s.flaws) {
    const int j = matchOf(t, r.flaws);
    ASSERT_GE(j, 0) << "flaw at x_2d " << t.x2d_mm << " not found";
    EXPECT_NEAR(r.flaws[static_cast<size_t>(j)].x2d_mm, t.x2d_mm, 0.3);
  }
  // From the calibrated origin alone, both are off by the shift. (The glow of the edge drawn
  // 12 mm inside the calibrated face is then a line as narrow as a flaw, along the whole billet:
  // telling it from a flaw is what tracking the edges is for.)
  DetectionConfig fixed;
  fixed.track_face_edges = false;
  const StreamRun u = detect(s, fixed, cam, true);
  for (MtFlaw t : s.flaws) {
    t.x2d_mm += 12.0;
    const int j = matchOf(t, u.flaws);
    ASSERT_GE(j, 0) << "flaw drawn at x_2d " << t.x2d_mm << " not found";
    EXPECT_NEAR(u.flaws[static_cast<size_t>(j)].x2d_mm, t.x2d_mm, 0.3);
  }
  for (const DetectedFlaw& f : u.flaws) {
    EXPECT_TRUE(std::abs(f.x2d_mm - 63.0) > 5.0) << f.x2d_mm;
  }
}

TEST(Detection, FlawRunningOffTheEndIsFlagged) {
  MtStreamConfig s = oneFlaw(400.0);
  s.flaws[0].start_mm = 350.0;  // runs past the 600 mm tail
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  EXPECT_TRUE(r.flaws[0].open_at_end);
  EXPECT_NEAR(r.flaws[0].start_mm, 350.0, 1.5);
}

TEST(Detection, FlawAtTheHeadIsFlaggedOpenAtStart) {
  MtStreamConfig s = oneFlaw(200.0);
  s.flaws[0].start_mm = -20.0;  // began before the first frame's row 0
  const StreamRun r = detect(s);
  ASSERT_EQ(r.flaws.size(), 1u);
  EXPECT_TRUE(r.flaws[0].open_at_start);
}

TEST(Detection, BadFramesGetTypedStatuses) {
  const MtStreamConfig s = oneFlaw();
  FlawDetector d(Face::kA, cameraFor(s));
  const auto f0 = bm::testing::generateMtFrame(s, 0);
  EXPECT_EQ(d.push(cv::Mat(100, 100, CV_8UC1, cv::Scalar(30)), 1).status, FrameStatus::kWrongSize);
  EXPECT_EQ(d.push(cv::Mat(s.height, s.width, CV_8UC3, cv::Scalar(30)), 1).status,
            FrameStatus::kWrongType);
  EXPECT_EQ(d.push(cv::Mat(s.height, s.width, CV_32FC1, cv::Scalar(30)), 1).status,
            FrameStatus::kWrongType);
  EXPECT_EQ(d.push(cv::Mat(), 1).status, FrameStatus::kWrongType);
  EXPECT_EQ(d.push(f0.image, 1000).status, FrameStatus::kOk);
  const auto late = d.push(f0.image, 999);
  EXPECT_EQ(late.status, FrameStatus::kOutOfOrder);
  EXPECT_NE(late.message.find("999"), std::string::npos);
  EXPECT_EQ(d.push(f0.image, 1000).status, FrameStatus::kOutOfOrder);
  EXPECT_EQ(d.push(cv::Mat(s.height, s.width, CV_8UC1, cv::Scalar(0)), 1050).status,
            FrameStatus::kBlank);
  EXPECT_EQ(d.push(cv::Mat(s.height, s.width, CV_8UC1, cv::Scalar(255)), 1100).status,
            FrameStatus::kSaturated);
  d.finish();
  EXPECT_EQ(d.push(f0.image, 5000).status, FrameStatus::kOutOfOrder);
}

TEST(Detection, InvalidConfigurationIsRefusedByName) {
  DetectionConfig cfg;
  cfg.min_length_mm = -1;
  cfg.descriptor.grid = 0;
  DetectionCameraConfig cam;
  cam.mm_per_px = 0;
  FlawDetector d(Face::kA, cam, cfg);
  EXPECT_NE(d.configError().find("camera.mm_per_px"), std::string::npos);
  EXPECT_NE(d.configError().find("detection.min_length_mm"), std::string::npos);
  EXPECT_NE(d.configError().find("descriptor.grid"), std::string::npos);
  EXPECT_EQ(d.push(cv::Mat(1216, 1936, CV_8UC1, cv::Scalar(30)), 0).status,
            FrameStatus::kInvalidConfig);
}

TEST(Detection, BlindFrameInterruptsAndIsFlagged) {
  MtStreamConfig s = oneFlaw(450.0);
  FlawDetector d(Face::kA, cameraFor(s));
  const int n = bm::testing::mtFrameCount(s);
  std::vector<DetectedFlaw> flaws;
  for (int k = 0; k < n; ++k) {
    auto f = bm::testing::generateMtFrame(s, k);
    if (k == 3) f.image.setTo(0);  // the lights went off for one frame
    d.push(f.image, f.encoder_count);
  }
  d.finish();
  flaws = d.takeFlaws();
  ASSERT_FALSE(flaws.empty());
  EXPECT_TRUE(std::any_of(flaws.begin(), flaws.end(),
                          [](const DetectedFlaw& f) { return f.crosses_blind_frame; }));
  EXPECT_EQ(d.frames()[3].status, FrameStatus::kBlank);
}

/// Frames drawn by hand, with what the generator lacks: the indication's halo, a bump on it,
/// and a billet pushed across between frames. The face spans x_2d 0..60 mm, with corner glow.
struct HandStream {
  static constexpr double kMmPerPx = 0.1, kStep = 40.0;
  static constexpr int kW = 900, kH = 400;
  double line_x = 30.0, line_start = 100.0, line_length = 80.0;
  double bump_until_mm = 0.0;  ///< a bump on the halo's left flank from the start to here
  bool glow = false;           ///< corner glow at both edges
  int shift_from_frame = -1;   ///< from this frame on, the billet lies shift_mm further across
  double shift_mm = 0.0;
  double width_seen_after_mm = 60.0;  ///< and its face looks this wide (turned: foreshortened)
  bool flipped = false;  ///< the camera mounted the other way round: x_2d grows toward column 0
  int misread_frame = -1;     ///< in this frame the far edge's glow lies misread_mm inside the face
  double misread_mm = 0.0;    ///< (a bright line beside the edge, the edge's own glow gone)
  double frames_to_mm = 300.0;     ///< frames pushed while their row 0 lies before this
  int tail_told_after_frame = -1;  ///< >= 0: the billet's length is not in the camera config but
  double tail_mm = 300.0;          ///< told (setBilletLength) after pushing this frame

  DetectionCameraConfig camera() const {
    DetectionCameraConfig cam;
    cam.width_px = kW;
    cam.height_px = kH;
    cam.mm_per_px = cam.mm_per_px_along = kMmPerPx;
    cam.x_origin_px = kOriginPx;
    cam.counts_per_mm = 1.0;
    cam.face_min_x2d_mm = 0.0;
    cam.face_max_x2d_mm = 60.0;
    cam.billet_length_mm = tail_told_after_frame >= 0 ? 0.0 : 300.0;
    if (flipped) {
      cam.flip_columns = true;
      cam.x_origin_px = kW - 1 - kOriginPx;
    }
    return cam;
  }
  static constexpr double kOriginPx = 150.0;  ///< x_2d = 0's column, unflipped
  std::vector<DetectedFlaw> run(FlawDetector& d) const {
    const DetectionCameraConfig cam = camera();
    cv::RNG rng(7);
    std::vector<DetectedFlaw> found;
    for (int k = 0; k * kStep < frames_to_mm; ++k) {
      const bool after = shift_from_frame >= 0 && k >= shift_from_frame;
      const double shift = after ? shift_mm : 0.0;
      const double scale = after ? 60.0 / width_seen_after_mm : 1.0;  // face mm per image mm
      cv::Mat img(kH, kW, CV_8UC1);
      for (int r = 0; r < kH; ++r) {
        const double along = k * kStep + r * kMmPerPx;
        const bool on = along >= line_start && along <= line_start + line_length;
        const bool bump = on && along <= bump_until_mm;
        for (int c = 0; c < kW; ++c) {
          const double x = ((c - kOriginPx) * kMmPerPx - shift) * scale;  // on the face (unflipped)
          const double u = x - line_x;
          double v = (x >= 0.0 && x <= 60.0 ? 30.0 : 10.0) + rng.gaussian(2.0);
          const double far_glow = k == misread_frame ? 60.0 - misread_mm : 60.0;
          if (glow) v += 60.0 * (std::exp(-0.5 * std::pow(x / 1.2, 2)) + std::exp(-0.5 * std::pow((x - far_glow) / 1.2, 2)));
          if (on) {
            const double a = 0.548 * 1.6, q = (u / a) * (u / a);
            v += 90.0 * std::exp(-q * q) + 12.0 * std::exp(-0.5 * std::pow(u / 2.72, 2));
          }
          if (bump) v += 6.0 * std::exp(-0.5 * std::pow((u + 2.4) / 0.25, 2));
          img.at<std::uint8_t>(r, c) = cv::saturate_cast<std::uint8_t>(v);
        }
      }
      if (flipped) cv::flip(img, img, 1);  // columns only: rows keep running toward the tail
      d.push(img, static_cast<std::int64_t>(k * kStep));
      if (k == tail_told_after_frame) d.setBilletLength(tail_mm);
      for (auto& f : d.takeFlaws()) found.push_back(std::move(f));
    }
    d.finish();
    for (auto& f : d.takeFlaws()) found.push_back(std::move(f));
    return found;
  }
};

// The indication's faint halo (the leakage field either side of the line) is above the peak
// threshold; where noise or a particle puts a local maximum on its flank, the half-maximum run
// from that maximum covers the line beside it. That maximum is not a peak of its own: the peak
// is the line's. Before, such strips gave a wide peak, tracked apart and rejected as too wide,
// and the flaw began where the flank stopped having maxima (9.5 mm late on a rendered frame).
TEST(Detection, AMaximumOnTheHalosFlankIsNotAPeakBesideTheLine) {
  HandStream s;
  s.bump_until_mm = s.line_start + 10.0;
  FlawDetector d(Face::kA, s.camera(), DetectionConfig{});
  const std::vector<DetectedFlaw> found = s.run(d);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].x2d_mm, s.line_x, 0.15);
  EXPECT_NEAR(found[0].start_mm, s.line_start, 1.0);
  EXPECT_NEAR(found[0].length_mm, s.line_length, 2.0);
  EXPECT_NEAR(found[0].width_mm, 1.6, 0.4);
  // Noise on the halo's far flank may chain into short tracks; nothing is tracked on the line.
  for (const auto& rej : d.rejected()) {
    EXPECT_GT(std::abs(rej.x2d_mm - s.line_x), 2.0) << "a second line on the flaw, rejected as " << toString(rej.reason)
                                                   << " from " << rej.start_mm << " mm, " << rej.width_mm << " mm wide";
  }
}

/// The column of the x_2d = 0 edge in a frame of `s`, signed so that it grows with x_2d: the low
/// column, or the high one negated when the camera is flipped (x_2d grows toward column 0).
double originEdge(const HandStream& s, const bm::pipeline::FrameReport& f) {
  return s.flipped ? -f.edge_hi_px : f.edge_lo_px;
}

/// Runs `s` with the face's edges tracked: one flaw, at x2d within x_tol, starting and as long as
/// drawn, and the step's own frame has the edges moved by the step (within edge_tol_px).
void expectOneFlawThroughTheStep(const HandStream& s, double x2d, double x_tol, double edge_tol_px) {
  DetectionConfig cfg;
  cfg.track_face_edges = true;
  FlawDetector d(Face::kA, s.camera(), cfg);
  const std::vector<DetectedFlaw> found = s.run(d);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].x2d_mm, x2d, x_tol);
  EXPECT_NEAR(found[0].start_mm, s.line_start, 1.0);
  EXPECT_NEAR(found[0].length_mm, s.line_length, 2.0);
  const auto& frames = d.frames();
  const int k = s.shift_from_frame;
  ASSERT_GT(static_cast<int>(frames.size()), k);
  EXPECT_NEAR(originEdge(s, frames[static_cast<size_t>(k)]) - originEdge(s, frames[static_cast<size_t>(k - 1)]),
              s.shift_mm / HandStream::kMmPerPx, edge_tol_px);
}

// The cleaning section's brushes push the billet across while it is still under the 2D cameras:
// from one frame to the next a line moves across the image with its face. Tracked on the face
// (the frame's corner glow gives its shift), it stays one line at its place on the face. Before,
// a 1.5 mm push split a 490 mm flaw in two, and its second half was a false detection. A step
// beyond the pair tolerance (3 mm; a twisted billet's head coming onto the next roller moved its
// face 2.5-7 mm in one frame) is followed at once too: a glow pair of the tracked edges' width
// is the face's. Before, the frame of the step kept the old edges for as many frames as their
// medians took to follow, and the line split.
TEST(Detection, ALineStaysOneWhenTheBilletIsPushedAcrossBetweenFrames) {
  for (const bool flipped : {false, true})
  for (const double shift : {1.5, -2.0, 7.0, -6.0}) {
    HandStream s;
    s.flipped = flipped;
    s.glow = true;
    s.line_x = 22.0;
    s.line_start = 60.0;
    s.line_length = 200.0;
    s.shift_from_frame = 4;  // frames 3 and 4 meet at 160 mm, on the line
    s.shift_mm = shift;
    SCOPED_TRACE("push " + std::to_string(shift) + " mm" + (flipped ? ", camera flipped" : ""));
    expectOneFlawThroughTheStep(s, s.line_x, 0.15, 2.0);
  }
}

// A billet thrown across between two frames (as a bowed billet's head was by the twin's grooves
// before their lead-in) moves the face 8 mm in one frame and
// turns it, so that it looks 3 mm narrower: both edges move the same way, by more than the pair
// tolerance, and the step is followed in that frame. Before, a pair of another width than the
// tracked edges' was taken for a misread edge until the next frame found it too: the frame of
// the step kept the old edges, a line starting in it was read 8 mm across from its place (or
// split, its first piece too short), and the corners' glow was read as lines on the face.
/// A line 4 mm below the face's centre starting in frame 4 (160-200 mm), the frame of a step of
/// shift_mm after which the face looks width_seen_mm wide; and where x_2d reads it: from the
/// face's centre as seen, at the calibrated scale.
HandStream turnedStep(double shift_mm, double width_seen_mm) {
  HandStream s;
  s.glow = true;
  s.line_x = 26.0;
  s.line_start = 170.0;
  s.line_length = 100.0;
  s.shift_from_frame = 4;
  s.shift_mm = shift_mm;
  s.width_seen_after_mm = width_seen_mm;
  return s;
}
double x2dSeen(const HandStream& s) { return 30.0 - 4.0 * s.width_seen_after_mm / 60.0; }

TEST(Detection, AStepThatAlsoTurnsTheFaceIsFollowedInItsFrame) {
  for (const double shift : {8.0, -8.0}) {
    const HandStream s = turnedStep(shift, 57.0);
    SCOPED_TRACE("step " + std::to_string(shift) + " mm");
    // x_2d from the face's centre as seen, at the calibrated scale: 30 - 4 * 57 / 60. The step's
    // own frame has the new edges (the glow's peak, blurred by the face's own edge, lies within
    // half a mm of its place).
    expectOneFlawThroughTheStep(s, x2dSeen(s), 0.2, 5.0);
  }
}

// A billet rolled in its groove by a push (1.8 degrees in 0.5 s at three times the nominal
// perturbations, `perturbations.scale=3`) moves its face some 3 mm across in one frame and shows
// it narrower: here one edge moves 3.6 mm, the other 2.6 mm, less than the pair tolerance
// (3 mm), the centre 3.1 mm, and the width changes by more than the step tolerance (0.5 mm).
// Two moves of one sign, the lesser beyond the step tolerance and at least half the greater
// (`detection.edge_step_balance`), are a step. Before, the pair was taken for a misread edge and the frame kept the old edges: a
// line starting in that frame lost its piece there (here the first 30 mm; in the twin's trial
// that piece, read 3.7 mm across from its place, was reported as the flaw and chalked there,
// and the line's rest, in the next frames, as a false detection).
TEST(Detection, ABilletRolledAcrossByLessThanThePairToleranceIsFollowedInItsFrame) {
  for (const bool flipped : {false, true})
  for (const double shift : {3.6, -2.6}) {  // the lower edge moves by the shift, the upper 1 mm less
    HandStream s = turnedStep(shift, 59.0);
    s.flipped = flipped;
    SCOPED_TRACE("step " + std::to_string(shift) + " mm" + (flipped ? ", camera flipped" : ""));
    expectOneFlawThroughTheStep(s, x2dSeen(s), 0.2, 5.0);
    // Only equal moves a step (balance 1): the step's own frame keeps the old edges.
    DetectionConfig strict;
    strict.track_face_edges = true;
    strict.edge_step_balance = 1.0;
    FlawDetector d(Face::kA, s.camera(), strict);
    const std::vector<DetectedFlaw> found = s.run(d);
    ASSERT_FALSE(found.empty());
    const bool one_in_place = found.size() == 1u && std::abs(found[0].x2d_mm - x2dSeen(s)) < 0.2 &&
                              std::abs(found[0].start_mm - s.line_start) < 1.0;
    EXPECT_FALSE(one_in_place) << "without the balanced moves the step's frame is read as before";
  }
}

// The other side of the balance. Two edge moves of one sign, the lesser less than half the
// greater (drawn 2 and 4.6 mm, found 2.0 and 4.5 mm: the centre 3.3 mm across, beyond the pair
// tolerance, and the face seen 2.5 mm wider, within it of the calibrated width) are a misread
// pair: the frame keeps the tracked edges (its report has none of its own), and the next frame,
// finding the same pair, takes it as the step. With a balance below their ratio (0.44) the same
// moves are a step in their own frame. (The face is widened here: a pair's width is held within
// the pair tolerance of the calibrated width, and this face is seen a little narrower than that
// already, so narrowed moves whose centre lies beyond the tolerance come out nearly equal.)
TEST(Detection, AnUnbalancedPairIsAMisreadEdgeUntilTheNextFrameFindsItToo) {
  for (const bool flipped : {false, true})
  for (const double shift : {2.0, -4.6}) {  // the lower edge moves by the shift, the upper by 2.6 mm more
    HandStream s = turnedStep(shift, 62.6);
    s.flipped = flipped;
    s.line_start = 240.0;  // in frame 6, after the step has been taken either way
    s.line_length = 40.0;
    SCOPED_TRACE("step " + std::to_string(shift) + " mm" + (flipped ? ", camera flipped" : ""));
    for (const double balance : {DetectionConfig{}.edge_step_balance, 0.3}) {
      SCOPED_TRACE("balance " + std::to_string(balance));
      DetectionConfig cfg;
      cfg.track_face_edges = true;
      cfg.edge_step_balance = balance;
      FlawDetector d(Face::kA, s.camera(), cfg);
      const std::vector<DetectedFlaw> found = s.run(d);
      ASSERT_EQ(found.size(), 1u);
      EXPECT_NEAR(found[0].x2d_mm, x2dSeen(s), 0.2);
      const auto& frames = d.frames();
      ASSERT_GT(frames.size(), 5u);
      const double moved5 = originEdge(s, frames[5]) - originEdge(s, frames[3]);
      EXPECT_NEAR(moved5, shift / HandStream::kMmPerPx, 5.0);
      const bool step_in_its_frame = std::isfinite(frames[4].edge_lo_px) && std::isfinite(frames[4].edge_hi_px);
      EXPECT_EQ(step_in_its_frame, balance < 0.44) << "frame 4: " << frames[4].edge_lo_px << ", " << frames[4].edge_hi_px;
    }
  }
}

// A bright line 7 mm inside the face, the far edge's own glow gone in one frame: no pair is
// found there (a pair's width must lie within the pair tolerance of the calibrated width), and
// the frame keeps the tracked edges; a line starting in that frame is read in place. (This is
// the pair's width window, not the step rule's balance: the frame has no pair to weigh.)
TEST(Detection, AFarEdgeMisreadBeyondThePairToleranceLeavesTheTrackedEdges) {
  for (const bool flipped : {false, true}) {
    HandStream s = turnedStep(0.0, 60.0);
    s.shift_from_frame = -1;  // no step
    s.flipped = flipped;
    s.misread_frame = 4;
    s.misread_mm = 7.0;
    SCOPED_TRACE(flipped ? "camera flipped" : "camera as mounted");
    DetectionConfig cfg;
    cfg.track_face_edges = true;
    FlawDetector d(Face::kA, s.camera(), cfg);
    const std::vector<DetectedFlaw> found = s.run(d);
    ASSERT_EQ(found.size(), 1u);
    EXPECT_NEAR(found[0].x2d_mm, s.line_x, 0.2);
    EXPECT_NEAR(found[0].start_mm, s.line_start, 1.0);
    EXPECT_NEAR(found[0].length_mm, s.line_length, 2.0);
    const auto& frames = d.frames();
    ASSERT_GT(frames.size(), 5u);
    EXPECT_TRUE(std::isnan(frames[4].edge_lo_px) && std::isnan(frames[4].edge_hi_px))
        << "taken: " << frames[4].edge_lo_px << ", " << frames[4].edge_hi_px;
    EXPECT_NEAR(frames[5].edge_lo_px, frames[3].edge_lo_px, 2.0);
    EXPECT_NEAR(frames[5].edge_hi_px, frames[3].edge_hi_px, 2.0);
  }
}

// A step that carries the face's far edge out of the image (a billet thrown across the
// camera's view by 18 mm, more than the edge search's reach around where the camera was
// calibrated once the tracked edges had wandered): the edge still in view, with its partner one
// tracked width beyond the border, is the pair. Before, the image border's column was taken for
// the far edge's glow, or no pair was found at all and the old edges were kept: a line starting
// in that frame was read 18 mm across from its place and split, and the corners' glow was read
// as lines (at 20 mm of bow, one flaw missed and 2 false detections of it on one trial).
TEST(Detection, AStepThatTakesTheFarEdgeOutOfViewIsFollowedByTheEdgeInView) {
  for (const bool flipped : {false, true})
  for (const double shift : {18.0, -18.0}) {
    HandStream s;
    s.flipped = flipped;
    s.glow = true;
    s.line_x = shift > 0 ? 26.0 : 40.0;  // in view after the step either way
    s.line_start = 170.0;                // in frame 4 (160-200 mm), the step's
    s.line_length = 100.0;
    s.shift_from_frame = 4;
    s.shift_mm = shift;
    SCOPED_TRACE("step " + std::to_string(shift) + " mm" + (flipped ? ", camera flipped" : ""));
    expectOneFlawThroughTheStep(s, s.line_x, 0.2, 5.0);
  }
}

// The frames that show a billet's tail show what lies behind it: the tail's end face seen
// obliquely, the gap, the next billet's head (on a train of 20 billets, pieces of the end face's
// texture were reported as lines starting 1-16 mm past the 14 m billet, on 5 tails). Once the
// detection photo-eye has seen the tail, nothing past it is this billet's.
TEST(Detection, NothingPastTheTailIsAFlawOnceTheTailIsKnown) {
  auto run = [](double line_start, double line_length, bool told) {
    HandStream s;
    s.line_start = line_start;
    s.line_length = line_length;
    s.frames_to_mm = 360.0;           // frames on past the tail at 300 mm, as a camera sees them
    s.tail_told_after_frame = told ? 7 : 1000;  // frame 7 (280-320 mm) shows the tail
    FlawDetector d(Face::kA, s.camera(), DetectionConfig{});
    std::vector<DetectedFlaw> found = s.run(d);
    return std::make_pair(std::move(found), d.rejected());
  };
  {
    SCOPED_TRACE("a line wholly past the tail");
    const auto [not_told, rejected_not_told] = run(305.0, 40.0, false);
    ASSERT_EQ(not_told.size(), 1u) << "without the tail the line past it is taken for this billet's";
    const auto [found, rejected] = run(305.0, 40.0, true);
    EXPECT_TRUE(found.empty());
    bool beyond = false;
    for (const auto& r : rejected) beyond = beyond || (r.reason == bm::pipeline::RejectReason::kBeyondTail &&
                                                       std::abs(r.x2d_mm - 30.0) < 0.5);
    EXPECT_TRUE(beyond) << "the line is kept among the rejected, as beyond_tail";
  }
  {
    SCOPED_TRACE("a line running past the tail");
    const auto [found, rejected] = run(250.0, 90.0, true);
    ASSERT_EQ(found.size(), 1u);
    EXPECT_NEAR(found[0].start_mm, 250.0, 1.0);
    EXPECT_NEAR(found[0].length_mm, 50.0, 1.0) << "it ends at the tail";
  }
}

TEST(Detection, SameFramesGiveTheSameReport) {
  const MtStreamConfig s = oneFlaw();
  const StreamRun a = detect(s), b = detect(s);
  ASSERT_EQ(a.flaws.size(), b.flaws.size());
  for (size_t i = 0; i < a.flaws.size(); ++i) {
    EXPECT_EQ(a.flaws[i].x2d_mm, b.flaws[i].x2d_mm);
    EXPECT_EQ(a.flaws[i].start_mm, b.flaws[i].start_mm);
    EXPECT_EQ(a.flaws[i].descriptor->values, b.flaws[i].descriptor->values);
  }
}

// The figures over many flaws at 1936 x 1216 with every kind of false indication.
TEST(DetectionAccuracy, RecallPrecisionAndGeometryOverManyFlaws) {
  const int billets = 24;
  int truths = 0, found_true = 0, detections = 0;
  std::vector<double> ex, es, el;
  for (int b = 0; b < billets; ++b) {
    MtStreamConfig s;
    s.seed = 100 + b;
    s.billet_length_mm = 1800.0;
    s.counts_per_mm = 2.0;
    s.flaws = bm::testing::randomFlaws(9, s.billet_length_mm, s.face_width_mm, 3.0, s.seed);
    s.clutter.scratches = 25;
    s.clutter.clumps = 15;
    s.clutter.specks = 15;
    const StreamRun r = detect(s);
    truths += static_cast<int>(s.flaws.size());
    detections += static_cast<int>(r.flaws.size());
    std::vector<char> used(r.flaws.size(), 0);
    for (const MtFlaw& t : s.flaws) {
      const int j = matchOf(t, r.flaws);
      if (j < 0) {
        std::printf("  missed: billet %d x %.1f start %.1f length %.1f contrast %.1f dash %.1f\n", b,
                    t.x2d_mm, t.start_mm, t.length_mm, t.contrast_sigma, t.dash_period_mm);
        continue;
      }
      ++found_true;
      used[static_cast<size_t>(j)] = 1;
      const DetectedFlaw& f = r.flaws[static_cast<size_t>(j)];
      ex.push_back(std::abs(f.x2d_mm - t.x2d_mm));
      es.push_back(std::abs(f.start_mm - t.start_mm));
      // A dashed line ends with its last lit dash.
      double end = t.start_mm + t.length_mm;
      if (t.dash_period_mm > 0) {
        const double k = std::floor(t.length_mm / t.dash_period_mm);
        end = std::min(end, t.start_mm + k * t.dash_period_mm + t.dash_duty * t.dash_period_mm);
      }
      el.push_back(std::abs(f.length_mm - (end - t.start_mm)));
      if (es.back() > 1.5 || el.back() > 2.0) {
        std::printf("  off: billet %d x %.1f start %.1f (found %.1f) length %.1f (found %.1f) "
                    "contrast %.1f dash %.1f\n", b, t.x2d_mm, t.start_mm, f.start_mm, end - t.start_mm,
                    f.length_mm, t.contrast_sigma, t.dash_period_mm);
      }
    }
    for (size_t j = 0; j < r.flaws.size(); ++j) {
      if (!used[j]) {
        std::printf("  false: billet %d x %.1f start %.1f length %.1f width %.2f score %.1f\n", b,
                    r.flaws[j].x2d_mm, r.flaws[j].start_mm, r.flaws[j].length_mm,
                    r.flaws[j].width_mm, r.flaws[j].score);
      }
    }
  }
  const double recall = static_cast<double>(found_true) / truths;
  const double precision = detections ? static_cast<double>(found_true) / detections : 0.0;
  const double x95 = quantile(ex, 0.95), s_max = *std::max_element(es.begin(), es.end());
  const double s95 = quantile(es, 0.95), l95 = quantile(el, 0.95);
  const double l_max = *std::max_element(el.begin(), el.end());
  std::printf("detection accuracy: %d flaws, recall %.4f, precision %.4f, x2d p95 %.3f mm, "
              "start p95 %.3f max %.3f mm, length p95 %.3f max %.3f mm\n",
              truths, recall, precision, x95, s95, s_max, l95, l_max);
  EXPECT_GE(truths, 200);
  EXPECT_GE(recall, 0.99);
  EXPECT_GE(precision, 0.99);
  EXPECT_LE(x95, 0.3);
  // The bounds hold for the 95th percentile; the few flaws beyond them are those that clutter
  // touches at an end (a scratch running into the start, a clump on it) or whose last dash is
  // too short to see. docs/figures.md quotes both figures.
  EXPECT_LE(s95, 1.0 + 1.0 / 2.0);  // 1 mm plus one encoder step (0.5 mm)
  EXPECT_LE(l95, 2.0);
  const auto within = [](const std::vector<double>& v, double b) {
    return static_cast<double>(std::count_if(v.begin(), v.end(), [&](double e) { return e <= b; })) / v.size();
  };
  std::printf("within bounds: start %.3f, length %.3f\n", within(es, 1.5), within(el, 2.0));
  EXPECT_GE(within(es, 1.5), 0.97);
  EXPECT_GE(within(el, 2.0), 0.95);
}
