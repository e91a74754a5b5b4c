#include "joint_limits.hpp"

namespace cobot {

void velocity_box(const Vector& q, const Vector& q_min, const Vector& q_max, const Vector& v_max, double rho_i,
                  double rho_s, double xi, double dt, Vector& lower, Vector& upper) {
  const double gain = xi / (rho_i - rho_s);
  // The largest speed toward a limit at distance ``margin``.
  const auto speed = [&](double margin, double v) {
    const double damped = margin < rho_i ? np_min(v, gain * (margin - rho_s)) : v;
    return np_max(np_min(damped, margin / dt), 0.0);
  };
  for (Eigen::Index j = 0; j < q.size(); ++j) {
    lower[j] = -speed(q[j] - q_min[j], v_max[j]);
    upper[j] = speed((q[j] - q_max[j]) * -1.0, v_max[j]);
  }
}

void JointLimits::bounds(const KinematicState& state, const RobotDescription& robot, double dt,
                         const Vector& previous_qd, Vector& lower, Vector& upper) const {
  velocity_box(state.q, robot.q_min, robot.q_max, robot.v_max, values.rho_i, values.rho_s, values.xi, dt, lower, upper);
  for (Eigen::Index j = 0; j < lower.size(); ++j) {
    const double step = robot.a_max[j] * dt, low = lower[j], high = upper[j];
    lower[j] = np_clip(previous_qd[j] - step, low, high);
    upper[j] = np_clip(previous_qd[j] + step, low, high);
  }
}

bool JointLimits::block(TermContext&, const Period& period, QpBlock& block) {
  block.lower(Column::qd, *period.qd_lower);
  block.upper(Column::qd, *period.qd_upper);
  return true;
}

}  // namespace cobot
