#include "relaxation.hpp"

#include "tracking.hpp"

namespace cobot {

namespace {

constexpr double kApproachGain = 10.0;  // ξ_e [1/s]: the deviation nears its envelope no faster than ξ_e·(room left)
// The hand speed and acceleration the return to the path may ask of the arm, per row.
constexpr double kReturnSpeed = 0.5;                       // [m/s, rad/s]
constexpr double kReturnAcceleration = 0.5;                // [m/s², rad/s²]
constexpr double kQuinticPeakRate = 15.0 / 8;              // max σ'(x)
const double kQuinticPeakCurvature = 10 / std::sqrt(3.0);  // max |σ''(x)|
constexpr double kReturnOrder = 3;  // in the closing ramp the deviation shrinks no faster than (time left)³

// σ of the closing ramp: 0 until T_f − T_ρ, 1 at T_f.
double ramp_down(double t, double duration, double t_rho) { return quintic((t - (duration - t_rho)) / t_rho); }

// The largest deviation per row that the closing quintic brings back in ``t_rho`` within the
// return's speed and acceleration.
double return_reach(double t_rho) {
  return py_min(kReturnSpeed * t_rho / kQuinticPeakRate,
                kReturnAcceleration * std::pow(t_rho, 2) / kQuinticPeakCurvature);
}

}  // namespace

double ramp(double t, double duration, double t_rho) {
  t_rho = py_min(t_rho, duration / 2);
  if (t_rho <= 0.0) return 0.0;
  return quintic(t / t_rho) - ramp_down(t, duration, t_rho);
}

double stiffness(double t, double duration, double t_rho, double q_low, double q_high, Profile profile) {
  const double s = ramp(t, duration, t_rho);
  if (profile == Profile::value) return q_high + (q_low - q_high) * s;
  return std::pow(q_low, s) * std::pow(q_high, 1.0 - s);
}

Relaxation::Relaxation(const Robot& robot)
    : least_squares_(6 * robot.tasks(), robot.nv(),
                     std::numeric_limits<double>::epsilon() * std::max(6 * robot.tasks(), robot.nv())) {
  const int rows = 6 * robot.tasks(), n = robot.nv();
  for (Vector* v : {&bound_, &envelope_, &hold_, &lower_, &upper_, &wanted_, &reached_, &r_dot_, &rhs_})
    *v = Vector::Zero(rows);
  qd_ = step_ = Vector::Zero(n);
}

void Relaxation::reserve(const Period& period, Layout& layout) const {
  if (active(period)) layout.add(Column::relaxation, 6 * period.tasks());
}

double Relaxation::weight(const Period& period) const {
  if (period.force_relaxation) return kStiffWeight * period.q_weight;
  const RelaxationParameters& v = values;
  return py_min(stiffness(period.t, period.duration, v.t_rho, v.q_low, v.q_high, v.profile),
                kStiffWeight * period.q_weight);
}

bool Relaxation::reachable(const KinematicState& state, const Period& period) {
  const auto& J = state.J;
  task_velocity(state, *period.target_positions, *period.target_rotations, period.dt, r_dot_);
  r_dot_ *= period.task_scale;
  const Vector &lower = *period.qd_lower, &upper = *period.qd_upper;
  for (Eigen::Index j = 0; j < qd_.size(); ++j) qd_[j] = np_min(np_max((*period.qd_previous)[j], lower[j]), upper[j]);
  rhs_ = r_dot_ - wanted_;
  rhs_.noalias() -= J * qd_;
  if (!J.allFinite()) return false;      // numpy's lstsq raises: the SVD does not converge
  least_squares_.solve(J, rhs_, step_);  // the least-squares step of smallest norm
  bool moving = false;
  double fraction = 0.0;
  for (Eigen::Index j = 0; j < step_.size(); ++j) {
    if (step_[j] == 0) continue;
    const double room = step_[j] > 0 ? upper[j] - qd_[j] : lower[j] - qd_[j], ratio = room / step_[j];
    fraction = moving ? np_min(fraction, ratio) : ratio;
    moving = true;
  }
  fraction = moving ? py_min(1.0, fraction) : 0.0;
  qd_ += fraction * step_;
  reached_ = r_dot_;
  reached_.noalias() -= J * qd_;
  return true;
}

bool Relaxation::deviation_bound(const KinematicState& state, const Period& period) {
  const RelaxationParameters& v = values;
  const double t = period.t, duration = period.duration, dt = period.dt;
  const double t_rho = py_min(v.t_rho, duration / 2), reach = return_reach(t_rho) / dt;
  for (Eigen::Index k = 0; k < bound_.size(); ++k) bound_[k] = np_min(v.bound[k % 6], reach);
  envelope_ = bound_ * ramp(t, duration, t_rho);
  if (!period.reference_positions) {  // a caller without r(t): the envelope alone
    lower_ = -envelope_;
    upper_ = envelope_;
    return true;
  }
  // δ = e/T holds today's deviation e: r(t) seen from where the hand is.
  held_slack(state, period, hold_);
  for (Eigen::Index k = 0; k < hold_.size(); ++k) hold_[k] = np_clip(hold_[k], -bound_[k], bound_[k]);
  if (t < duration - t_rho) {
    // Until the closing ramp: δ within ±envelope, approached no faster than the gain times the
    // room left, so that the hand reaches the envelope's edge at rest.
    const double gain = kApproachGain * dt;
    lower_ = hold_ - gain * (envelope_ + hold_);
    upper_ = hold_ + gain * (envelope_ - hold_);
  } else {
    // In the closing ramp each row keeps its sign and shrinks at least as the closing quintic
    // does, and by no more than the fraction c·T/τ of what is left (τ the time left).
    const double step = period.task_scale * dt, left = duration - t;
    const double now = 1.0 - ramp_down(t, duration, t_rho), then = 1.0 - ramp_down(t + step, duration, t_rho);
    const double most = now > 0 ? then / now : 0.0;
    const double least = left > 0 ? py_min(py_max(1.0 - kReturnOrder * step / left, 0.0), most) : 0.0;
    for (Eigen::Index k = 0; k < hold_.size(); ++k) {
      lower_[k] = np_min(least * hold_[k], most * hold_[k]);
      upper_[k] = np_max(least * hold_[k], most * hold_[k]);
    }
  }
  for (Eigen::Index k = 0; k < hold_.size(); ++k) {
    lower_[k] = np_max(lower_[k], -bound_[k]);
    upper_[k] = np_min(upper_[k], bound_[k]);
    wanted_[k] = np_clip(hold_[k], lower_[k], upper_[k]);
  }
  // A box that holds the slack the arm reaches within its joint box never makes the QP infeasible.
  if (!reachable(state, period)) return false;
  for (Eigen::Index k = 0; k < hold_.size(); ++k) {
    lower_[k] = np_min(lower_[k], reached_[k]);
    upper_[k] = np_max(upper_[k], reached_[k]);
  }
  return true;
}

bool Relaxation::block(TermContext& context, const Period& period, QpBlock& block) {
  if (!active(period)) return true;
  if (period.force_relaxation) {
    block.lower(Column::relaxation, -kFallbackBound);
    block.upper(Column::relaxation, kFallbackBound);
  } else {
    if (!deviation_bound(context.state, period)) return false;
    block.lower(Column::relaxation, lower_);
    block.upper(Column::relaxation, upper_);
  }
  block.H(Column::relaxation, weight(period));
  return true;
}

}  // namespace cobot
