// Human awareness: keep the end effector near the person's gaze (docs/method.md §7), as
// solver/terms/human.py: the distance to the gaze ray, line or view cone (§8).
#pragma once

#include "term.hpp"

namespace cobot {

enum class Approach { linear, quadratic };

struct HumanAwarenessParameters {
  double beta = 0.0;  // weight of the gaze-distance objective (0 turns it off)
  Approach approach = Approach::quadratic;
  GazeModel model = GazeModel::ray;
  double half_angle = 15.0;  // the view cone's half-angle, model cone [degrees]
};

// Linear: cost β δ_h, T ∇d_hᵀ qd − δ_h ≤ 0. Quadratic: cost ½ β δ_h², T ∇d_hᵀ qd − δ_h = −d_h.
class HumanAwareness : public Term {
 public:
  static constexpr double kSlackBound = 1e3;  // δ_h⁺ [m]: loose, the slack's cost keeps it small

  HumanAwarenessParameters values;

  void reserve(const Period& period, Layout& layout) const override;
  Rows prepare(TermContext& context, const Period& period) override;
  bool block(TermContext& context, const Period& period, QpBlock& block) override;

 private:
  bool active(const Period& period) const;
};

}  // namespace cobot
