// Collision avoidance: the distance damper (docs/method.md §4), as solver/terms/collision.py.
#pragma once

#include "term.hpp"

namespace cobot {

// nᵀ J_p(q, p_robot) per pair: the speed at which each pair's robot point moves toward the
// other shape, per unit of qd (docs/method.md §4), into the first pairs.count rows of ``rows``.
template <class Rows>
void approach_rows(const KinematicState& state, const Robot& robot, const Pairs& pairs, Rows&& rows) {
  const auto& J = state.J_world;
  for (int p = 0; p < pairs.count; ++p) {
    // v_p = v_O + ω × p = v_O − p × ω, with v_O the velocity of the point at the world origin.
    const Vector3 point = pairs.p_robot.col(p), n = pairs.normal.col(p);
    const int joint = robot.description().capsule_joints[pairs.body[p]];
    for (Eigen::Index i = 0; i < J.cols(); ++i) {
      const Vector3 velocity = J.col(i).head<3>() - point.cross(J.col(i).tail<3>());
      rows(p, i) = n.dot(velocity * robot.supports()(joint, i));
    }
  }
}

struct CollisionParameters {
  bool enabled = true;
  double d_i = 0.15;  // influence distance [m]
  double d_s = 0.05;  // security distance [m]
  double xi = 1.0;    // approach gain: speed allowed at d_i [m/s]
};

// nᵀ J_p(q, p1) qd ≤ ξ (d − d_s)/(d_i − d_s) + nᵀ v_2 for every pair within d_i.
class CollisionAvoidance : public Term {
 public:
  CollisionParameters values;

  Rows prepare(TermContext& context, const Period& period) override;
  bool block(TermContext& context, const Period& period, QpBlock& block) override;
  // Whether the last period prepared made a row for an obstacle of index ``first`` or later
  // (the person's parts, which the controller puts after the scene's obstacles).
  bool rows_from(int first) const;

 private:
  bool active(const Period& period) const;
  Pairs pairs_;
};

}  // namespace cobot
