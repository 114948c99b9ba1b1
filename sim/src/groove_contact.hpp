#pragma once
// Bullet side of the billet-on-V-roller contact (private to sim/). A roller is a static
// collision object with a GrooveShape (the twin moves it for eccentricity); a billet a dynamic
// body with a compound shape. For every (billet, roller)
// pair the broadphase finds, GrooveContactAlgorithm writes the contacts itself: each groove wall
// touches the billet's lower face along the roller's contact line (the generator where a V-roller
// meets a flat face), represented by the two ends of that line clipped to the face's flat part,
// with the distance measured on the billet's exact (rounded, bent, twisted) section. Each contact
// carries the roller's surface velocity as Bullet's friction target (m_contactMotion1 along the
// travel tangent with BT_CONTACT_FLAG_LATERAL_FRICTION_INITIALIZED; the solver honours it only
// with SOLVER_ENABLE_FRICTION_DIRECTION_CACHING), so the rollers drive the billet by friction;
// the friction rows' CFM makes them creep as rolling contacts do.

#include <btBulletCollisionCommon.h>

#include "sim/scene.hpp"

namespace billetmark::sim::detail {

/// btCollisionObject::getUserIndex() of the twin's bodies.
enum BodyKind : int { kBodyOther = 0, kBodyBillet = 1, kBodyRoller = 2 };

/// What the contact needs of a billet (its body's user pointer).
struct BilletContactInfo {
  BilletGeometry geometry;
  btTransform T_body_B;  ///< B frame in the body's (centre of mass) frame
};

/// Contact model shared by every roller of one twin.
struct GrooveContactParams {
  double wall_from_m = 0.015;   ///< carrying part of each wall from the apex: relief, m
  double wall_to_m = 0.17;      ///< ... up to the flange, m
  double surface_speed_m_s = 0.2;
  double friction = 0.4;
  double rolling_friction = 0.0;
  double restitution = 0.0;
  double stiffness_n_m = 0.0;  ///< 0: rigid (Bullet's ERP)
  double damping_n_s_m = 0.0;
  double threshold_m = 0.002;
  double creep_coefficient_n = 0.0;  ///< 0: Coulomb stick
  double end_ramp_length_m = 0.0;  ///< contact surface recedes near the billet's ends ...
  double end_ramp_depth_m = 0.0;   ///< ... to this depth at the end face
  /// The roller's radius at its contact line, m: a billet end within lead_in_reach_m of a
  /// roller's contact line, off the billet, meets the roller's surface there, which falls away
  /// from the top by lead^2 / (2 radius): the end rides up onto the roller instead of arriving
  /// on the contact line already pressed into a wall.
  double roller_radius_m = 0.0;
  /// How far beyond a billet end a roller's contact line still touches it, m (0, or a
  /// roller_radius_m of 0: contacts on the contact line only). GrooveShape's box reaches this
  /// far along the travel either way.
  double lead_in_reach_m = 0.0;
};

/// The groove's bounding volume for the broadphase; the geometry lives in GrooveContactAlgorithm.
class GrooveShape final : public btCollisionShape {
 public:
  explicit GrooveShape(const GrooveContactParams& params);
  void getAabb(const btTransform& t, btVector3& aabb_min, btVector3& aabb_max) const override;
  void setLocalScaling(const btVector3& scaling) override { scaling_ = scaling; }
  const btVector3& getLocalScaling() const override { return scaling_; }
  void calculateLocalInertia(btScalar, btVector3& inertia) const override { inertia.setZero(); }
  const char* getName() const override { return "BilletmarkGroove"; }
  void setMargin(btScalar margin) override { margin_ = margin; }
  btScalar getMargin() const override { return margin_; }
  btScalar getContactBreakingThreshold(btScalar) const override { return threshold_; }

 private:
  btVector3 local_min_;
  btVector3 local_max_;
  btVector3 scaling_{1, 1, 1};
  btScalar margin_ = 0.0;
  btScalar threshold_ = 0.002;
};

/// Registers the groove contact for (compound, groove) pairs on `dispatcher`. `params` and the
/// returned create function must outlive the dispatcher.
class GrooveContactCreateFunc final : public btCollisionAlgorithmCreateFunc {
 public:
  explicit GrooveContactCreateFunc(const GrooveContactParams* params) : params_(params) {}
  btCollisionAlgorithm* CreateCollisionAlgorithm(btCollisionAlgorithmConstructionInfo& ci,
                                                 const btCollisionObjectWrapper* body0,
                                                 const btCollisionObjectWrapper* body1) override;
  static void registerOn(btCollisionDispatcher& dispatcher, GrooveContactCreateFunc& func);

 private:
  const GrooveContactParams* params_;
};

}  // namespace billetmark::sim::detail
