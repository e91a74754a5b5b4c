// Trajectory relaxation: a slack δ ∈ R⁶ per end effector on the tracking rows, its stiffness
// profile and the box on δ that opens with the ramp and brings the hand back to the path
// (docs/method.md §5, §5.1), as solver/terms/relaxation.py.
#pragma once

#include "../least_squares.hpp"
#include "term.hpp"

namespace cobot {

enum class Profile { log, value };

struct RelaxationParameters {
  bool enabled = false;
  double t_rho = 1.0;   // T_ρ: time to go from stiff to relaxed and back [s]
  double q_low = 0.01;  // Q_low: slack weight in the relaxed window
  double q_high = 1e8;  // Q_high: slack weight at the start and end
  Profile profile = Profile::log;
  Eigen::Matrix<double, 6, 1> bound = Eigen::Matrix<double, 6, 1>::Constant(20.0);  // δ⁺ per row [m/s, rad/s]
};

// How far the trajectory is into its relaxed window: 0 at both ends, 1 between, with quintic
// ramps of ``t_rho`` (capped at half the duration).
double ramp(double t, double duration, double t_rho);
// f_e(t): Q_high at both ends of the trajectory, Q_low between, the quintic run in log f_e or in f_e.
double stiffness(double t, double duration, double t_rho, double q_low, double q_high, Profile profile);

// Cost ½ f_e(t) ‖δ‖², the box on δ; the tracking rows become J qd + δ = ṙ.
class Relaxation : public Term {
 public:
  // The cap on the slack weight, times q_weight: above it ProxQP stalls and the box already pins δ.
  static constexpr double kStiffWeight = 1e4;
  // Forced on by the fallback ladder (docs/method.md §12): a bound that never binds.
  static constexpr double kFallbackBound = 1e3;  // [m/s, rad/s]

  explicit Relaxation(const Robot& robot);

  RelaxationParameters values;

  void reserve(const Period& period, Layout& layout) const override;
  bool block(TermContext& context, const Period& period, QpBlock& block) override;

 private:
  bool active(const Period& period) const { return values.enabled || period.force_relaxation; }
  double weight(const Period& period) const;
  // The box on δ this period into lower_, upper_; false where Python's least squares raises.
  bool deviation_bound(const KinematicState& state, const Period& period);
  // The slack the arm gets when it heads for ``wanted_`` from its previous command, as far as
  // this period's joint box lets it, into ``reached_``.
  bool reachable(const KinematicState& state, const Period& period);

  Vector bound_, envelope_, hold_, lower_, upper_, wanted_, reached_, r_dot_, rhs_, qd_, step_;
  LeastSquares least_squares_;
};

}  // namespace cobot
