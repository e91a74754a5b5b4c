#include "human.hpp"

namespace cobot {

bool HumanAwareness::active(const Period& period) const {
  return values.beta > 0 && period.human != nullptr && period.secondary;
}

void HumanAwareness::reserve(const Period& period, Layout& layout) const {
  if (active(period)) layout.add(Column::gaze, 1);
}

Rows HumanAwareness::prepare(TermContext&, const Period& period) {
  if (!active(period)) return {};
  return values.approach == Approach::linear ? Rows{0, 1} : Rows{1, 0};
}

bool HumanAwareness::block(TermContext& context, const Period& period, QpBlock& block) {
  if (!active(period)) return true;
  const KinematicState& state = context.state;
  const GazePoint gaze = closest_gaze_point(state.ee_position.col(0), period.human->eye, period.human->gaze,
                                            values.model, values.half_angle);
  block.info.has_gaze = true;
  block.info.gaze_point = gaze.point;
  block.info.gaze_distance = gaze.distance;
  // T ∇d_hᵀ = T (row · J_p), in that order.
  const auto fill = [&](auto rows) {
    rows.noalias() = gaze.row.transpose() * state.J.topRows<3>();
    rows *= period.dt;
  };
  if (values.approach == Approach::linear) {
    // The column holds w = β δ_h, the cost in its own units (solver/terms/human.py says why).
    block.g(Column::gaze, 1.0);
    fill(block.C(Column::qd));
    block.C(Column::gaze, -1.0 / values.beta);
    block.u()[0] = 0.0;
    block.lower(Column::gaze, -values.beta * gaze.distance);
    block.upper(Column::gaze, values.beta * kSlackBound);
  } else {
    block.H(Column::gaze, values.beta);
    fill(block.A(Column::qd));
    block.A(Column::gaze, -1.0);
    block.b()[0] = -gaze.distance;
    block.lower(Column::gaze, 0.0);
    block.upper(Column::gaze, kSlackBound);
  }
  return true;
}

}  // namespace cobot
