// The singularity guard (docs/method.md §11), as solver/terms/singularity.py: not a QP term,
// it scales the pace at which the caller advances along the trajectory, from 1 at m_slow down
// to 0 at m_stop (normalised manipulability), with the quintic of §5.
#pragma once

#include "term.hpp"

namespace cobot {

struct SingularityParameters {
  bool enabled = true;
  double m_slow = 0.05;
  double m_stop = 0.01;
};

class SingularityGuard : public Term {
 public:
  SingularityParameters values;

  // How fast the caller should advance the trajectory this period (1: full speed).
  double time_scale(const KinematicState& state, double m_max) const;

  bool block(TermContext&, const Period&, QpBlock&) override { return true; }
};

}  // namespace cobot
