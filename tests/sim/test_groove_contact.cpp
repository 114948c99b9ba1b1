// The billet-on-V-roller contact on its own: one roller, one billet placed by hand, the contacts
// the groove's algorithm writes for them (sim/src/groove_contact.hpp, private to the twin).

#include <gtest/gtest.h>

#include <BulletCollision/CollisionDispatch/btCollisionObjectWrapper.h>
#include <btBulletCollisionCommon.h>

#include <cmath>
#include <vector>

#include "groove_contact.hpp"
#include "sim/scene.hpp"

namespace billetmark::sim {
namespace {

using detail::BilletContactInfo;
using detail::GrooveContactCreateFunc;
using detail::GrooveContactParams;
using detail::GrooveShape;

const double kSqrt2 = std::sqrt(2.0);

struct ContactPoint {
  int slot;         ///< 2 * wall + end
  double distance;  ///< > 0: a gap, m
  btVector3 on_roller;
};

/// The contacts of a roller whose groove apex (its contact line's lowest point) lies at the world
/// origin, with a straight 140 mm billet of `length_m` whose head is at world Y `head_y_m`, lying
/// along -Y, seated in the groove and then lowered by `pressed_m`.
std::vector<ContactPoint> contacts(const GrooveContactParams& params, double length_m, double head_y_m,
                                   double pressed_m = 0.0) {
  BilletContactInfo info;
  info.geometry.length_m = length_m;
  info.T_body_B.setIdentity();
  // Seated: its lower faces on the walls, its ridge (B's origin) a diagonal above the apex.
  const double ridge_z = kSqrt2 * info.geometry.width_m - pressed_m;

  btDefaultCollisionConfiguration configuration;
  btCollisionDispatcher dispatcher(&configuration);
  btCompoundShape billet_shape;
  btCollisionObject billet;
  billet.setCollisionShape(&billet_shape);
  billet.setUserIndex(detail::kBodyBillet);
  billet.setUserPointer(&info);
  billet.setWorldTransform(btTransform(btMatrix3x3::getIdentity(), btVector3(0.0, head_y_m, ridge_z)));
  GrooveShape groove_shape(params);
  btCollisionObject roller;
  roller.setCollisionShape(&groove_shape);
  roller.setUserIndex(detail::kBodyRoller);
  roller.setWorldTransform(btTransform::getIdentity());

  GrooveContactCreateFunc create(&params);
  btCollisionAlgorithmConstructionInfo ci(&dispatcher, 1);
  btCollisionObjectWrapper billet_w(nullptr, &billet_shape, &billet, billet.getWorldTransform(), -1, -1);
  btCollisionObjectWrapper roller_w(nullptr, &groove_shape, &roller, roller.getWorldTransform(), -1, -1);
  btCollisionAlgorithm* algorithm = create.CreateCollisionAlgorithm(ci, &billet_w, &roller_w);
  std::vector<ContactPoint> out;
  if (algorithm == nullptr) return out;
  btDispatcherInfo dispatch_info;
  dispatch_info.m_timeStep = 0.001;
  algorithm->processCollision(&billet_w, &roller_w, dispatch_info, nullptr);
  btManifoldArray manifolds;
  algorithm->getAllContactManifolds(manifolds);
  for (int m = 0; m < manifolds.size(); ++m)
    for (int i = 0; i < manifolds[m]->getNumContacts(); ++i) {
      const btManifoldPoint& cp = manifolds[m]->getContactPoint(i);
      out.push_back({cp.m_index1, cp.getDistance(), cp.getPositionWorldOnB()});
    }
  algorithm->~btCollisionAlgorithm();
  dispatcher.freeCollisionAlgorithm(algorithm);
  return out;
}

/// The twin's contact with its default roller, and no rounded end edge (it would add its own
/// recess at the end).
GrooveContactParams defaultRoller() {
  GrooveContactParams p;
  p.roller_radius_m = 0.15;
  p.lead_in_reach_m = 0.075;
  return p;
}

double fallAt(const GrooveContactParams& p, double lead_m) { return lead_m * lead_m / (2.0 * p.roller_radius_m); }

TEST(GrooveContact, ASeatedBilletTouchesBothWallsAtBothEndsOfTheContactLine) {
  const GrooveContactParams p = defaultRoller();
  const std::vector<ContactPoint> seated = contacts(p, 6.0, 3.0);
  ASSERT_EQ(seated.size(), 4U);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(seated[static_cast<std::size_t>(i)].slot, i);
    EXPECT_NEAR(seated[static_cast<std::size_t>(i)].distance, 0.0, 1e-9);
  }
  // Lowered 1 mm into the groove: 1 mm / sqrt 2 into each wall.
  const std::vector<ContactPoint> lowered = contacts(p, 6.0, 3.0, 0.001);
  ASSERT_EQ(lowered.size(), 4U);
  for (const ContactPoint& c : lowered) EXPECT_NEAR(c.distance, -0.001 / kSqrt2, 1e-9);
}

TEST(GrooveContact, AHeadJustShortOfTheContactLineMeetsTheRollersFallenSurface) {
  const GrooveContactParams p = defaultRoller();
  // Pressed 20 mm in, so that the lead-in's contacts stay within the contact threshold.
  const double pressed = 0.02;
  for (const double lead : {0.001, 0.02, 0.05, 0.07}) {
    SCOPED_TRACE(lead);
    // The head `lead` short of the roller's contact line; then the tail `lead` past it.
    for (const double head_y : {-lead, 6.0 + lead}) {
      const std::vector<ContactPoint> cs = contacts(p, 6.0, head_y, pressed);
      ASSERT_EQ(cs.size(), 4U);
      const double end_y = head_y < 0.0 ? head_y : head_y - 6.0;
      for (const ContactPoint& c : cs) {
        EXPECT_NEAR(c.distance, (fallAt(p, lead) - pressed) / kSqrt2, 1e-9);
        EXPECT_NEAR(c.on_roller.y(), end_y, 1e-9);  // on the end's section
      }
      // The lowest point of each wall: the relief's end, fallen by lead^2 / (2 R).
      EXPECT_NEAR(cs[0].on_roller.z(), p.wall_from_m / kSqrt2 - fallAt(p, lead), 1e-9);
      EXPECT_NEAR(cs[2].on_roller.z(), p.wall_from_m / kSqrt2 - fallAt(p, lead), 1e-9);
    }
  }
}

TEST(GrooveContact, TheContactIsContinuousAsAnEndCrossesTheContactLine) {
  const GrooveContactParams p = defaultRoller();
  const double eps = 1e-7;
  for (const double pressed : {0.0, 0.005}) {
    const std::vector<ContactPoint> on = contacts(p, 6.0, eps, pressed);    // head just past it
    const std::vector<ContactPoint> off = contacts(p, 6.0, -eps, pressed);  // head just short
    ASSERT_EQ(on.size(), 4U);
    ASSERT_EQ(off.size(), on.size());
    for (std::size_t i = 0; i < on.size(); ++i) {
      EXPECT_EQ(off[i].slot, on[i].slot);
      EXPECT_NEAR(off[i].distance, on[i].distance, 1e-9);
      EXPECT_NEAR(off[i].on_roller.distance(on[i].on_roller), 0.0, 1e-6);
    }
  }
}

TEST(GrooveContact, BeyondTheLeadInsReachNothingTouchesHoweverDeep) {
  const GrooveContactParams p = defaultRoller();
  // 40 mm in: the surface 75 mm beyond the head has fallen only 19 mm.
  EXPECT_EQ(contacts(p, 6.0, -0.074, 0.04).size(), 4U);
  EXPECT_TRUE(contacts(p, 6.0, -0.076, 0.04).empty());
  EXPECT_TRUE(contacts(p, 6.0, 6.076, 0.04).empty());
}

TEST(GrooveContact, WithoutTheLeadInOnlyTheContactLineTouches) {
  GrooveContactParams p = defaultRoller();
  p.lead_in_reach_m = 0.0;
  EXPECT_EQ(contacts(p, 6.0, 0.001, 0.02).size(), 4U);
  EXPECT_TRUE(contacts(p, 6.0, -0.001, 0.02).empty());
  EXPECT_TRUE(contacts(p, 6.0, 6.001, 0.02).empty());
  // The same with no roller radius to fall away over.
  p = defaultRoller();
  p.roller_radius_m = 0.0;
  EXPECT_EQ(contacts(p, 6.0, 0.001, 0.02).size(), 4U);
  EXPECT_TRUE(contacts(p, 6.0, -0.001, 0.02).empty());
}

TEST(GrooveContact, TheGroovesBoxReachesOverTheLeadIn) {
  // The broadphase pairs a roller with a billet only where their boxes meet: the groove's must
  // reach along the travel beyond the lead-in on both sides, or the lead-in's contacts never come.
  for (const double reach : {0.0, 0.075, 0.12}) {
    GrooveContactParams p = defaultRoller();
    p.lead_in_reach_m = reach;
    const GrooveShape shape(p);
    btVector3 lo, hi;
    shape.getAabb(btTransform::getIdentity(), lo, hi);
    SCOPED_TRACE(reach);
    EXPECT_GE(hi.y(), reach);
    EXPECT_LE(lo.y(), -reach);
    EXPECT_GE(hi.y(), 0.05);  // the contact line's own neighbourhood, with the lead-in off
    // Across and up, the walls from the apex to the flange.
    EXPECT_GE(hi.x(), p.wall_to_m / kSqrt2);
    EXPECT_LE(lo.x(), -p.wall_to_m / kSqrt2);
    EXPECT_GE(hi.z(), p.wall_to_m / kSqrt2);
  }
}

}  // namespace
}  // namespace billetmark::sim
