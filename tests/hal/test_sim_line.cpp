// The twin's 2D trigger and encoder E1: each billet's frames start at its head, and E1 counts
// the whole billet between the detection eye's edges.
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
