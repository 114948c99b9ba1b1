#include "groove_contact.hpp"

#include <BulletCollision/CollisionDispatch/btCollisionObjectWrapper.h>
#include <BulletDynamics/Dynamics/btRigidBody.h>
#include <LinearMath/btAabbUtil2.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <new>

#include "sim/billet_surface.hpp"

namespace billetmark::sim::detail {
namespace {

const double kSqrt2 = std::sqrt(2.0);

Eigen::Vector3d toEigen(const btVector3& v) { return {v.x(), v.y(), v.z()}; }
btVector3 toBt(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

class GrooveContactAlgorithm final : public btCollisionAlgorithm {
 public:
  GrooveContactAlgorithm(const btCollisionAlgorithmConstructionInfo& ci, const btCollisionObject* billet,
                         const btCollisionObject* roller, const GrooveContactParams* params)
      : btCollisionAlgorithm(ci), billet_(billet), roller_(roller), params_(params) {
    manifold_ = m_dispatcher->getNewManifold(billet_, roller_);
  }
  ~GrooveContactAlgorithm() override {
    if (manifold_ != nullptr) m_dispatcher->releaseManifold(manifold_);
  }

  void processCollision(const btCollisionObjectWrapper*, const btCollisionObjectWrapper*,
                        const btDispatcherInfo& info, btManifoldResult*) override {
    writeContacts(info.m_timeStep);
  }
  btScalar calculateTimeOfImpact(btCollisionObject*, btCollisionObject*, const btDispatcherInfo&,
                                 btManifoldResult*) override {
    return 1.0;
  }
  void getAllContactManifolds(btManifoldArray& manifolds) override {
    if (manifold_ != nullptr) manifolds.push_back(manifold_);
  }

 private:
  void writeContacts(double dt);

  const btCollisionObject* billet_;
  const btCollisionObject* roller_;
  const GrooveContactParams* params_;
  btPersistentManifold* manifold_ = nullptr;
};

void GrooveContactAlgorithm::writeContacts(double dt) {
  const auto* info = static_cast<const BilletContactInfo*>(billet_->getUserPointer());
  const BilletGeometry& g = info->geometry;
  const GrooveContactParams& p = *params_;
  const btTransform& T_W_body = billet_->getWorldTransform();
  const btTransform& T_W_G = roller_->getWorldTransform();
  const btTransform T_W_B = T_W_body * info->T_body_B;
  const btTransform T_B_W = T_W_B.inverse();

  // This step's contacts, by slot (wall, end), committed to the manifold at the end.
  struct Contact {
    int slot;
    btVector3 on_billet, on_roller, normal, t1, t2;
    double distance, motion1, friction_cfm;
  };
  std::array<Contact, 4> found;
  int n_found = 0;

  const double h = 0.5 * g.width_m;
  const double r = g.corner_radius_m;
  const btVector3 travel_w = T_W_G.getBasis().getColumn(1);
  btVector3 apex_w = T_W_G.getOrigin();
  Eigen::Vector3d apex_b = toEigen(T_B_W * apex_w);

  // The contact line runs across the groove at the roller's Y: one section of the billet
  // serves both walls.
  double along = -apex_b.y();
  // A roller whose contact line lies just beyond an end touches that end's section where its
  // surface has fallen away from the top: the apex moved back onto the end section and down by
  // lead^2 / (2 R), at the contact radius for the whole wall (up the wall the radius grows, to
  // about 1.6 R at the upper contact point, and the surface falls less: contacts high on the
  // wall come a little late). The normal stays the wall's: the roller lifts the end, it does not
  // push it back along the travel.
  const double lead = along < 0.0 ? -along : along > g.length_m ? along - g.length_m : 0.0;
  if (lead > 0.0) {
    const double reach = p.roller_radius_m > 0.0 ? p.lead_in_reach_m : 0.0;
    const double travel_along_b_y = (T_B_W.getBasis() * travel_w).y();
    if (!(lead < reach) || travel_along_b_y < 0.5) {  // out of reach (or the billet turned across the line)
      manifold_->clearManifold();
      return;
    }
    const double end_along = along < 0.0 ? 0.0 : g.length_m;
    apex_w += travel_w * ((-end_along - apex_b.y()) / travel_along_b_y) -
              T_W_G.getBasis().getColumn(2) * (lead * lead / (2.0 * p.roller_radius_m));
    apex_b = toEigen(T_B_W * apex_w);
    along = end_along;
  }
  const bool straight = g.bow_m == 0.0 && g.twist_rad_per_m == 0.0;
  const SectionMap map = straight ? SectionMap{} : sectionMap(g, along);
  const Eigen::Vector3d o = straight ? apex_b : map.toStraight(apex_b);
  const double z0 = o.z() - centreAxisOffset(g).z();
  const btMatrix3x3 R_B_W = T_B_W.getBasis();

  for (int wall = 0; wall < 2; ++wall) {
    // Up-slope direction of the wall in G: +X wall (wall 0) rises toward +X, -X wall toward -X.
    const double sx = wall == 0 ? 1.0 : -1.0;
    const btVector3 up_w = T_W_G.getBasis() * btVector3(sx / kSqrt2, 0.0, 1.0 / kSqrt2);
    const Eigen::Vector3d up_b = toEigen(R_B_W * up_w);
    const Eigen::Vector3d u = straight ? up_b : Eigen::Vector3d(map.rotation.transpose() * up_b);
    // The wall line in the square's axes: alpha(s), beta(s) (billet_surface.hpp).
    const double alpha0 = (o.x() + z0) / kSqrt2, alpha1 = (u.x() + u.z()) / kSqrt2;
    const double beta0 = (z0 - o.x()) / kSqrt2, beta1 = (u.z() - u.x()) / kSqrt2;
    // +X wall on the lower +X face (beta = -h, face coordinate alpha + h); -X wall on the lower
    // -X face (alpha = -h, face coordinate beta + h). Distance > 0 outside the billet.
    const double f0 = (wall == 0 ? alpha0 : beta0) + h, f1 = wall == 0 ? alpha1 : beta1;
    const double d0 = -((wall == 0 ? beta0 : alpha0) + h), d1 = -(wall == 0 ? beta1 : alpha1);
    if (f1 < 0.5) continue;  // the face is not lying along this wall (billet turned over)
    const double s_lo = std::max(p.wall_from_m, (r - f0) / f1);
    const double s_hi = std::min(p.wall_to_m, (g.width_m - r - f0) / f1);
    if (s_hi - s_lo < 1e-6) continue;
    const Eigen::Vector3d normal_straight =
        wall == 0 ? Eigen::Vector3d(1.0, 0.0, -1.0) / kSqrt2 : Eigen::Vector3d(-1.0, 0.0, -1.0) / kSqrt2;
    const btVector3 billet_normal_w =
        T_W_B.getBasis() * toBt(straight ? normal_straight : Eigen::Vector3d(map.rotation * normal_straight));
    const btVector3 normal_on_roller = -billet_normal_w;  // from the roller toward the billet
    btVector3 t1 = travel_w - normal_on_roller * normal_on_roller.dot(travel_w);
    t1.normalize();
    const btVector3 t2 = normal_on_roller.cross(t1).normalized();
    for (int end = 0; end < 2; ++end) {
      const double s = end == 0 ? s_lo : s_hi;
      double end_along = -(apex_b.y() + s * up_b.y());
      if (lead > 0.0) end_along = std::clamp(end_along, 0.0, g.length_m);  // on the end section
      if (end_along < 0.0 || end_along > g.length_m) continue;
      double distance = d0 + s * d1;
      if (p.end_ramp_length_m > 0.0) {  // the rounded cut edge of the head and the tail
        const double from_end = std::min(end_along, g.length_m - end_along);
        if (from_end < p.end_ramp_length_m) distance += p.end_ramp_depth_m * (1.0 - from_end / p.end_ramp_length_m);
      }
      if (distance > p.threshold_m) continue;
      const btVector3 on_roller = apex_w + s * up_w;
      const btVector3 on_billet = on_roller + normal_on_roller * distance;
      Contact& c = found[static_cast<std::size_t>(n_found++)];
      c.slot = 2 * wall + end;
      c.on_billet = on_billet;
      c.on_roller = on_roller;
      c.normal = normal_on_roller;
      c.t1 = t1;
      c.t2 = t2;
      c.distance = distance;
      // Conveyor: the solver drives t1 . (v_billet - v_roller) to t1 . (surface speed * travel).
      c.motion1 = p.surface_speed_m_s * t1.dot(travel_w);
      // Rolling-contact creep: Bullet's friction rows settle at a slip of cfm * denom * impulse
      // (denom: the row's inverse effective mass), so cfm = V / (f denom dt) slips at F V / f.
      // One cfm serves both rows; it is set for the across-wall row, where creep matters (along
      // travel the drive force is small and the denominators are of the same order).
      c.friction_cfm = 0.0;
      const btRigidBody* body = btRigidBody::upcast(billet_);
      const double rolling_speed = std::abs(p.surface_speed_m_s);
      if (p.creep_coefficient_n > 0.0 && rolling_speed > 0.0 && body != nullptr && dt > 0.0) {
        const btVector3 lever = on_billet - body->getCenterOfMassPosition();
        const btVector3 arm = body->getInvInertiaTensorWorld() * lever.cross(t2);
        const double denom = body->getInvMass() + t2.dot(arm.cross(lever));
        // Bullet leaves cfm out of the row's denominator: its iteration converges only while
        // cfm < 1, so very soft creep on a light billet is capped (it then sticks harder).
        if (denom > 0.0) c.friction_cfm = std::min(0.5, rolling_speed / (p.creep_coefficient_n * denom * dt));
      }
    }
  }

  // Commit. Same slots as last step (the steady state): refresh the points in place, keeping
  // their impulses for the warm start. Otherwise rebuild, carrying impulses over by slot.
  auto fill = [&](btManifoldPoint& cp, const Contact& c) {
    cp.m_localPointA = T_W_body.invXform(c.on_billet);
    cp.m_localPointB = T_W_G.invXform(c.on_roller);
    cp.m_positionWorldOnA = c.on_billet;
    cp.m_positionWorldOnB = c.on_roller;
    cp.m_normalWorldOnB = c.normal;
    cp.m_distance1 = c.distance;
    cp.m_lateralFrictionDir1 = c.t1;
    cp.m_lateralFrictionDir2 = c.t2;
    cp.m_contactMotion1 = c.motion1;
    cp.m_contactMotion2 = 0.0;
    cp.m_frictionCFM = c.friction_cfm;
  };
  bool same_slots = manifold_->getNumContacts() == n_found;
  for (int i = 0; same_slots && i < n_found; ++i)
    same_slots = manifold_->getContactPoint(i).m_index1 == found[static_cast<std::size_t>(i)].slot;
  if (same_slots) {
    for (int i = 0; i < n_found; ++i) {
      btManifoldPoint& cp = manifold_->getContactPoint(i);
      fill(cp, found[static_cast<std::size_t>(i)]);
      ++cp.m_lifeTime;
    }
    return;
  }
  struct Saved {
    btScalar normal = 0.0, lateral1 = 0.0, lateral2 = 0.0;
  };
  std::array<Saved, 4> saved{};
  for (int i = 0; i < manifold_->getNumContacts(); ++i) {
    const btManifoldPoint& cp = manifold_->getContactPoint(i);
    if (cp.m_index1 >= 0 && cp.m_index1 < 4)
      saved[static_cast<std::size_t>(cp.m_index1)] = {cp.m_appliedImpulse, cp.m_appliedImpulseLateral1,
                                                      cp.m_appliedImpulseLateral2};
  }
  manifold_->clearManifold();
  for (int i = 0; i < n_found; ++i) {
    const Contact& c = found[static_cast<std::size_t>(i)];
    btManifoldPoint cp(btVector3(0, 0, 0), btVector3(0, 0, 0), c.normal, c.distance);
    fill(cp, c);
    cp.m_combinedFriction = p.friction;
    cp.m_combinedRollingFriction = p.rolling_friction;
    cp.m_combinedRestitution = p.restitution;
    cp.m_partId1 = c.slot / 2;
    cp.m_index1 = c.slot;
    cp.m_contactPointFlags = BT_CONTACT_FLAG_LATERAL_FRICTION_INITIALIZED;
    if (p.stiffness_n_m > 0.0) {
      cp.m_combinedContactStiffness1 = p.stiffness_n_m;
      cp.m_combinedContactDamping1 = p.damping_n_s_m;
      cp.m_contactPointFlags |= BT_CONTACT_FLAG_CONTACT_STIFFNESS_DAMPING;
    }
    const Saved& old = saved[static_cast<std::size_t>(c.slot)];
    cp.m_appliedImpulse = old.normal;
    cp.m_appliedImpulseLateral1 = old.lateral1;
    cp.m_appliedImpulseLateral2 = old.lateral2;
    manifold_->addManifoldPoint(cp);
  }
}

}  // namespace

GrooveShape::GrooveShape(const GrooveContactParams& params) : threshold_(params.threshold_m) {
  m_shapeType = CUSTOM_CONCAVE_SHAPE_TYPE;
  const double half_width = params.wall_to_m / kSqrt2 + 0.01;
  const double half_length = std::max(0.05, params.lead_in_reach_m + 0.01);
  local_min_ = btVector3(-half_width, -half_length, -0.02);
  local_max_ = btVector3(half_width, half_length, params.wall_to_m / kSqrt2 + 0.01);
}

void GrooveShape::getAabb(const btTransform& t, btVector3& aabb_min, btVector3& aabb_max) const {
  btTransformAabb(local_min_, local_max_, margin_, t, aabb_min, aabb_max);
}

btCollisionAlgorithm* GrooveContactCreateFunc::CreateCollisionAlgorithm(
    btCollisionAlgorithmConstructionInfo& ci, const btCollisionObjectWrapper* body0,
    const btCollisionObjectWrapper* body1) {
  const btCollisionObject* a = body0->getCollisionObject();
  const btCollisionObject* b = body1->getCollisionObject();
  const btCollisionObject* billet = a->getUserIndex() == kBodyBillet ? a : b;
  const btCollisionObject* roller = a->getUserIndex() == kBodyRoller ? a : b;
  if (billet->getUserIndex() != kBodyBillet || roller->getUserIndex() != kBodyRoller) return nullptr;
  void* mem = ci.m_dispatcher1->allocateCollisionAlgorithm(sizeof(GrooveContactAlgorithm));
  return new (mem) GrooveContactAlgorithm(ci, billet, roller, params_);
}

void GrooveContactCreateFunc::registerOn(btCollisionDispatcher& dispatcher, GrooveContactCreateFunc& func) {
  dispatcher.registerCollisionCreateFunc(COMPOUND_SHAPE_PROXYTYPE, CUSTOM_CONCAVE_SHAPE_TYPE, &func);
  dispatcher.registerCollisionCreateFunc(CUSTOM_CONCAVE_SHAPE_TYPE, COMPOUND_SHAPE_PROXYTYPE, &func);
}

}  // namespace billetmark::sim::detail
