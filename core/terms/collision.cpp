#include "collision.hpp"

namespace cobot {

bool CollisionAvoidance::active(const Period& period) const { return values.enabled && period.obstacles->count > 0; }

Rows CollisionAvoidance::prepare(TermContext& context, const Period& period) {
  if (!active(period)) {
    pairs_.count = 0;  // no row this period (rows_from)
    return {};
  }
  const KinematicState& state = context.state;
  capsule_pairs(state.capsule_a, state.capsule_b, context.kinematics.robot().description().capsule_radii,
                *period.obstacles, values.d_i, pairs_);
  return {0, pairs_.count};
}

bool CollisionAvoidance::rows_from(int first) const {
  for (int p = 0; p < pairs_.count; ++p)
    if (pairs_.obstacle[p] >= first) return true;
  return false;
}

bool CollisionAvoidance::block(TermContext& context, const Period& period, QpBlock& block) {
  if (!active(period)) return true;
  block.info.pairs = &pairs_;
  approach_rows(context.state, context.kinematics.robot(), pairs_, block.C(Column::qd));
  auto u = block.u();
  for (int p = 0; p < pairs_.count; ++p)
    u[p] = values.xi * (pairs_.distance[p] - values.d_s) / (values.d_i - values.d_s) +
           pairs_.normal.col(p).dot(period.obstacles->velocity.col(pairs_.obstacle[p]));
  return true;
}

}  // namespace cobot
