// The twin's 2D trigger and encoder E1: each billet's frames start at its head, and E1 counts
// the whole billet between the detection eye's edges; the 3D camera's exposure after its trigger.
#include <gtest/gtest.h>

#include <cstdint>
#include <optional>
#include <vector>

#include "hal/sim_line.hpp"

using namespace billetmark;

namespace {

struct BilletSeen {
  std::int64_t head = 0, tail = 0;  ///< E1 when the detection eye saw the head, the tail
  std::vector<std::int64_t> frames;  ///< E1 latched with each of camera A's frames
};

/// Two 5 m billets 0.3 m apart through the detection station, polled at every physics step.
std::vector<BilletSeen> passTwoBillets(const hal::SimLineConfig& c) {
  hal::SimLine line(c, 3);
  sim::BilletGeometry g;
  g.length_m = 5.0;
  line.twin().addBillet(g, {}, -0.5);
  line.twin().addBillet(g, {}, -0.5 - 5.0 - 0.3);
  for (hal::Device* d : std::initializer_list<hal::Device*>{&line.cameraA(), &line.e1(), &line.io()}) {
    EXPECT_EQ(d->open(), hal::Status::kOk);
    EXPECT_EQ(d->start(), hal::Status::kOk);
  }
  std::vector<BilletSeen> seen;
  bool eye = false;
  const double step = c.twin.physics.time_step_s;
  while (line.clock().nowS() < 60.0 && !(seen.size() == 2 && !eye)) {
    line.clock().waitUntil(line.clock().nowS() + step);
    const bool now = *line.io().photoEye("detection").value;
    const std::int64_t count = line.e1().read().value->count;
    if (now && !eye) seen.push_back({count, 0, {}});
    if (!now && eye) seen.back().tail = count;
    eye = now;
    for (auto f = line.cameraA().grab(0.0); f.ok(); f = line.cameraA().grab(0.0)) {
      if (!seen.empty()) seen.back().frames.push_back(*f.value->encoder_count);
    }
  }
  return seen;
}

}  // namespace

TEST(SimLineTrigger, EachBilletsFramesStartAtItsHeadAndE1CountsItWhole) {
  const hal::SimLineConfig c;
  const std::vector<BilletSeen> seen = passTwoBillets(c);
  ASSERT_EQ(seen.size(), 2u);
  hal::SimLine probe(c, 3);
  const double per_mm = probe.e1().countsPerMm();
  for (size_t b = 0; b < seen.size(); ++b) {
    SCOPED_TRACE("billet " + std::to_string(b));
    const BilletSeen& s = seen[b];
    // E1's wheel stands at the eye: it rolls on the billet from head to tail.
    EXPECT_NEAR(static_cast<double>(s.tail - s.head) / per_mm, 5000.0, 0.5);
    ASSERT_FALSE(s.frames.empty());
    // The first frame is taken as the eye sees the head (in the same physics step), then one
    // every trigger_every_mm from there, the last within one of the tail.
    EXPECT_EQ(s.frames.front(), s.head);
    // (At the first physics step that has it: a step moves the billet 0.2 mm.)
    for (size_t i = 1; i < s.frames.size(); ++i) {
      const double apart_mm = static_cast<double>(s.frames[i] - s.frames[i - 1]) / per_mm;
      EXPECT_GE(apart_mm, c.trigger_every_mm);
      EXPECT_LT(apart_mm, c.trigger_every_mm + 0.3);
    }
    EXPECT_LE(s.frames.back(), s.tail);
    EXPECT_GT(static_cast<double>(s.frames.back() - s.head) / per_mm, 5000.0 - c.trigger_every_mm);
  }

  // E1's wheel where the twin's layout puts E1 (the station's origin, 57 mm upstream of the
  // eye) and the trigger counting on through the gap: the wheel leaves each billet 57 mm before
  // the eye sees its tail.
  hal::SimLineConfig was = c;
  was.trigger_from_head = false;
  was.e1_at_detection_eye = false;
  const std::vector<BilletSeen> before = passTwoBillets(was);
  ASSERT_EQ(before.size(), 2u);
  for (const BilletSeen& s : before) EXPECT_LT(static_cast<double>(s.tail - s.head) / per_mm, 4950.0);
}

// E1 latches its count at the detection eye's edges, E2 at the 3D camera's eye's, in the
// physics step of the edge: read at every step, the latch is the count of the step that saw
// the edge; read at the controller's 5 ms, the count read is up to 5 ms of travel past it.
TEST(SimLineLatch, EachEncoderLatchesItsEyesEdgesInThePhysicsStepTheyCome) {
  const hal::SimLineConfig c;
  const double y3d = c.camera3d.T_world_camera.translation().y();
  const double eye = 0.5 * (hal::mtCameraGeometry(c.camera_a, sim::BilletFace::kA, c.layout).row0_y_m +
                            hal::mtCameraGeometry(c.camera_b, sim::BilletFace::kB, c.layout).row0_y_m);
  for (const double poll_s : {c.twin.physics.time_step_s, 0.005}) {
    SCOPED_TRACE("eyes read every " + std::to_string(poll_s * 1e3) + " ms");
    hal::SimLine line(c, 3);
    sim::BilletGeometry g;
    g.length_m = 5.0;
    line.twin().addBillet(g, {}, eye - 0.05);  // its head 50 mm short of the detection eye...
    line.twin().addBillet(g, {}, y3d - 0.05);  // ... and this one's of the 3D camera's
    for (hal::Device* d : std::initializer_list<hal::Device*>{&line.e1(), &line.e2(), &line.io()}) {
      ASSERT_EQ(d->open(), hal::Status::kOk);
      ASSERT_EQ(d->start(), hal::Status::kOk);
    }
    struct Station {
      const char* eye;
      hal::Encoder* e;
      bool seen = false;
      std::uint64_t sequence = 0;
      int edges = 0, behind = 0;
    };
    Station st[2] = {{"detection", &line.e1()}, {"camera3d", &line.e2()}};
    for (Station& s : st) {
      ASSERT_FALSE(*line.io().photoEye(s.eye).value) << s.eye;
      EXPECT_EQ(s.e->latch().value->sequence, 0u) << s.eye << ": no edge yet";
    }
    const double per_step_mm = 0.2 * c.twin.physics.time_step_s * 1e3;
    while (line.clock().nowS() < 26.5) {
      line.clock().waitUntil(line.clock().nowS() + poll_s);
      for (Station& s : st) {
        const bool now = *line.io().photoEye(s.eye).value;
        const auto l = s.e->latch();
        ASSERT_TRUE(l.ok()) << l.message;
        if (now == s.seen) {
          EXPECT_EQ(l.value->sequence, s.sequence) << s.eye << ": no edge, nothing latched";
          continue;
        }
        SCOPED_TRACE(std::string(s.eye) + (now ? " rising" : " falling"));
        s.seen = now;
        ++s.edges;
        EXPECT_EQ(l.value->sequence, s.sequence + 1);
        EXPECT_EQ(l.value->rising, now);
        s.sequence = l.value->sequence;
        const std::int64_t read = s.e->read().value->count;
        const double behind_mm = static_cast<double>(read - l.value->count) / s.e->countsPerMm();
        if (poll_s < 0.002) {
          EXPECT_EQ(l.value->count, read) << "latched in the step the eye saw it";
        } else {
          EXPECT_GE(behind_mm, 0.0);
          EXPECT_LE(behind_mm, 0.2 * poll_s * 1e3 * 1.2 + per_step_mm);
          s.behind += behind_mm > 0.0;
        }
      }
    }
    for (const Station& s : st) {
      EXPECT_EQ(s.edges, 2) << s.eye << ": its billet's head and tail";
      if (poll_s > 0.002) EXPECT_GE(s.behind, 1) << s.eye << ": a latch placed an edge before the reading";
    }
  }
  hal::SimLineConfig off = c;
  off.latch_eyes = false;
  hal::SimLine line(off, 3);
  ASSERT_EQ(line.e1().open(), hal::Status::kOk);
  ASSERT_EQ(line.e1().start(), hal::Status::kOk);
  EXPECT_EQ(line.e1().latch().status, hal::Status::kUnsupported);
}

namespace {

struct Frame3dAt {
  double trigger_s = 0.0;
  hal::Result<hal::Frame3D> frame = hal::Result<hal::Frame3D>::failure(hal::Status::kTimeout, "not fetched");
};

/// A 3 m billet running under the 3D camera, one frame triggered at trigger_s.
Frame3dAt frameTriggeredAt(double trigger_s, double exposure_delay_s) {
  hal::SimLineConfig c;
  c.camera3d_exposure_delay_s = exposure_delay_s;
  hal::SimLine line(c, 3);
  sim::BilletGeometry g;
  g.length_m = 3.0;
  line.twin().addBillet(g, {}, c.camera3d.T_world_camera.translation().y() + 1.5);
  hal::Camera3D& cam = line.camera3d();
  EXPECT_EQ(cam.open(), hal::Status::kOk);
  EXPECT_EQ(cam.start(), hal::Status::kOk);
  line.clock().waitUntil(trigger_s);
  Frame3dAt out;
  out.trigger_s = line.clock().nowS();
  EXPECT_EQ(cam.trigger(), hal::Status::kOk);
  out.frame = cam.fetch(c.acquisition_s + 0.1);
  return out;
}

}  // namespace

// The 3D camera exposes camera3d_exposure_delay_s after its trigger: its frame shows the line
// as a frame triggered that much later without the delay does, and carries that instant's time
// and E2 count.
TEST(SimLineCamera3d, AFrameShowsTheLineItsExposureDelayAfterItsTrigger) {
  const Frame3dAt late = frameTriggeredAt(0.5, 0.1);
  const Frame3dAt now = frameTriggeredAt(0.6, 0.0);
  ASSERT_TRUE(late.frame.ok()) << late.frame.message;
  ASSERT_TRUE(now.frame.ok()) << now.frame.message;
  EXPECT_NEAR(late.frame.value->timestamp_s, late.trigger_s + 0.1, 1e-9);
  EXPECT_NEAR(now.frame.value->timestamp_s, now.trigger_s, 1e-9);
  ASSERT_NEAR(late.frame.value->timestamp_s, now.frame.value->timestamp_s, 1e-9);
  EXPECT_EQ(late.frame.value->encoder_count, now.frame.value->encoder_count);
  EXPECT_TRUE(late.frame.value->depth == now.frame.value->depth) << "the same instant of the line";
  // The premise: the billet moved in the delay, so a frame of the trigger's instant differs.
  const Frame3dAt at_trigger = frameTriggeredAt(0.5, 0.0);
  ASSERT_TRUE(at_trigger.frame.ok());
  EXPECT_NE(at_trigger.frame.value->encoder_count, late.frame.value->encoder_count);
  EXPECT_FALSE(at_trigger.frame.value->depth == late.frame.value->depth);
}

TEST(SimLineCamera3d, AnExposureDelayBeyondTheAcquisitionIsRefused) {
  hal::SimLineConfig c;
  c.camera3d_exposure_delay_s = c.acquisition_s + 0.01;
  EXPECT_NE(c.validate().find("sensors.camera3d_exposure_delay_ms"), std::string::npos) << c.validate();
  c.camera3d_exposure_delay_s = -0.01;
  EXPECT_NE(c.validate().find("sensors.camera3d_exposure_delay_ms"), std::string::npos);
  c.camera3d_exposure_delay_s = c.acquisition_s;
  EXPECT_EQ(c.validate(), "");
}
