#include "ssm.hpp"

#include "collision.hpp"
#include "tracking.hpp"

namespace cobot {

double allowed_speed(double distance, double human_speed, const SpeedSeparationParameters& values, double estimated) {
  // The positive root of v²/(2a) + v·(T_r + v_h/a) + (v_h·T_r + C + Z − d) = 0, as 2·margin /
  // (b + √(b² + 2·margin/a)): without cancellation.
  const double t_r = values.reaction_time, a = values.deceleration;
  const double b = t_r + human_speed / a;
  const double margin = distance - human_speed * t_r - values.intrusion - values.uncertainty - estimated;  // d − S_p(0)
  return margin > 0 ? 2 * margin / (b + std::sqrt(b * b + 2 * np_max(margin, 0.0) / a)) : 0.0;
}

double protective_distance(double v_r, double v_h, const SpeedSeparationParameters& values, double estimated) {
  v_r = np_max(v_r, 0.0);
  const double t_r = values.reaction_time, a = values.deceleration;
  const double z = values.uncertainty + estimated;
  return v_h * (t_r + v_r / a) + v_r * t_r + v_r * v_r / (2 * a) + values.intrusion + z;
}

double Separation::clearance(const SpeedSeparationParameters& values) const {
  double clearance = std::numeric_limits<double>::infinity();
  for (int p = 0; p < pairs.count; ++p)
    clearance = np_min(clearance, pairs.distance[p] - protective_distance(0.0, human_speed[p], values, estimated));
  return clearance;
}

SpeedSeparation::SpeedSeparation(const Robot& robot)
    : r_dot_(Vector::Zero(6 * robot.tasks())),
      held_(Vector::Zero(6 * robot.tasks())),
      task_(Vector::Zero(robot.nv())),
      least_squares_(6 * robot.tasks(), robot.nv(), 1e-10) {}

const Separation* SpeedSeparation::monitor(const KinematicState& state, const Robot& robot, const Period& period) {
  if (!values.enabled || period.human == nullptr || !state.capsule_a.allFinite() || !state.capsule_b.allFinite())
    return nullptr;
  return &separation(state, robot, *period.human);
}

const Pairs& SpeedSeparation::pairs(const KinematicState& state, const Robot& robot, const Human& human) {
  parts_.count = 0;
  for (int k = 0; k < human.parts; ++k)
    parts_.add_capsule(human.part_a.col(k), human.part_b.col(k), human.part_radius[k], Vector3::Zero(),
                       Vector3::Zero());
  capsule_pairs(state.capsule_a, state.capsule_b, robot.description().capsule_radii, parts_,
                std::numeric_limits<double>::infinity(), separation_.pairs);
  return separation_.pairs;
}

const Separation& SpeedSeparation::separation(const KinematicState& state, const Robot& robot, const Human& human) {
  pairs(state, robot, human);
  Separation& s = separation_;
  const int count = s.pairs.count;
  if (s.allowed.size() < count) {  // grows only
    s.human_speed.resize(count);
    s.allowed.resize(count);
    s.rows.resize(count, robot.nv());
    speeds_.resize(count);
    keep_.resize(count);
  }
  s.closest = 0;
  s.estimated = human.uncertainty;
  for (int p = 0; p < count; ++p) {
    // v_h: the fastest approach of any point of the pair's part, −nᵀ v_part + spread, at least 0,
    // or the assumed speed.
    const int part = s.pairs.obstacle[p];
    s.human_speed[p] =
        human.measured
            ? np_max(-s.pairs.normal.col(p).dot(human.part_velocity.col(part)) + human.part_spread[part], 0.0)
            : values.human_speed;
    s.allowed[p] = allowed_speed(s.pairs.distance[p], s.human_speed[p], values, s.estimated);
    if (s.pairs.distance[p] < s.pairs.distance[s.closest]) s.closest = p;
  }
  approach_rows(state, robot, s.pairs, s.rows);
  return s;
}

double SpeedSeparation::time_scale(const Separation& watch, const KinematicState& state, const Period& period,
                                   double previous) {
  // qd_t = J⁺(ṙ − h): the least-norm joint velocity of the path's own motion, h the slack that
  // holds today's deviation (docs/method.md §5.1): a relaxed deviation held is no approach.
  const auto& J = state.J;
  task_velocity(state, *period.target_positions, *period.target_rotations, period.dt, r_dot_);
  r_dot_ *= period.task_scale;
  if (period.reference_positions) {
    held_slack(state, period, held_);
    r_dot_ -= held_;
  }
  const int count = watch.pairs.count;
  if (!J.allFinite() || !r_dot_.allFinite() || !watch.allowed.head(count).allFinite() ||
      !watch.rows.topRows(count).allFinite())
    return 0.0;
  least_squares_.solve(J, r_dot_, task_);
  // s = min over pairs of HEADROOM·v_max / max(v_t, SPEED_FLOOR), with v_t = nᵀ J_p qd_t.
  speeds_.head(count).noalias() = watch.rows.topRows(count) * task_;
  double target = std::numeric_limits<double>::infinity();
  for (int p = 0; p < count; ++p)
    target = np_min(target, kHeadroom * watch.allowed[p] / np_max(speeds_[p], kSpeedFloor));
  target = py_min(target, 1.0);
  // It falls as fast as that asks and rises by at most T/RESUME_TIME per period.
  return py_max(py_min(target, previous + period.dt / kResumeTime), 0.0);
}

Rows SpeedSeparation::prepare(TermContext&, const Period& period) {
  kept_ = 0;
  if (period.separation == nullptr) return {};
  const Separation& watch = *period.separation;
  const Vector &lower = *period.qd_lower, &upper = *period.qd_upper;
  for (int p = 0; p < watch.pairs.count; ++p) {
    double reach = 0.0;  // the fastest approach within the box
    for (Eigen::Index j = 0; j < lower.size(); ++j)
      reach += np_max(watch.rows(p, j) * lower[j], watch.rows(p, j) * upper[j]);
    if (watch.allowed[p] < reach) keep_[kept_++] = p;
  }
  return {0, kept_};
}

bool SpeedSeparation::block(TermContext&, const Period& period, QpBlock& block) {
  if (period.separation == nullptr) return true;
  const Separation& watch = *period.separation;
  block.info.separation = &watch;
  auto rows = block.C(Column::qd);
  auto u = block.u();
  for (int k = 0; k < kept_; ++k) {  // nᵀ J_p qd ≤ v_max(d)
    rows.row(k) = watch.rows.row(keep_[k]);
    u[k] = watch.allowed[keep_[k]];
  }
  return true;
}

}  // namespace cobot
