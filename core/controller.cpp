#include "controller.hpp"

#include <cstdio>

namespace cobot {

namespace {

// The fallback ladder (docs/method.md §12): each rung changes the period and solves again.
// Relaxation forced on, then the secondary objectives dropped, then the task scaled down,
// then a QP that only brakes (task 0) while it keeps every constraint.
struct Rung {
  Status status;
  bool force_relaxation;
  bool secondary;
  double task_scale;  // factor on the period's task scale; negative: unchanged
};

constexpr std::array<Rung, 5> kFallbacks = {{
    {Status::ok, false, true, -1.0},
    {Status::relaxed, true, true, -1.0},
    {Status::tracking_only, true, false, -1.0},
    {Status::task_scaled, true, false, 0.25},
    {Status::stopped, true, false, 0.0},
}};

// The protective stop's QP (solver/controller.py's HOLD): the hand held where it is (the task 0,
// strict), the secondary objectives dropped; it never flees the path.
Period held(Period period) {
  period.secondary = false;
  period.task_scale = 0.0;
  return period;
}

Period on_rung(Period period, const Rung& rung) {
  if (rung.status == Status::ok) return period;
  period.force_relaxation = rung.force_relaxation;
  period.secondary = rung.secondary;
  if (rung.task_scale >= 0.0) period.task_scale = rung.task_scale * period.task_scale;
  return period;
}

// np.nan_to_num: NaN to 0, ±∞ to the largest finite values.
double nan_to_num(double x) {
  if (std::isnan(x)) return 0.0;
  if (std::isinf(x)) return x > 0 ? std::numeric_limits<double>::max() : std::numeric_limits<double>::lowest();
  return x;
}

}  // namespace

// The ranges and rules are those of solver/terms' declarations, which declare every parameter;
// tests/test_core_parameters.py holds the two to each other.
void check(const Parameters& p) {
  const auto in = [](double value, double low, double high, const std::string& field) {
    if (std::isfinite(value) && value >= low && value <= high) return;
    char range[64];
    std::snprintf(range, sizeof range, "[%g, %g]", low, high);
    throw InvalidInput(field + ": expected a value in " + range);
  };
  in(p.tracking.q_weight, 1e-6, 1e6, "q_weight");
  in(p.joint_limits.rho_i, 1e-3, 1.0, "joint_limits.rho_i");
  in(p.joint_limits.rho_s, 0.0, 0.5, "joint_limits.rho_s");
  in(p.joint_limits.xi, 1e-3, 100.0, "joint_limits.xi");
  require(p.joint_limits.rho_s < p.joint_limits.rho_i, "joint_limits.rho_s: must be below joint_limits.rho_i");
  in(p.collision.d_i, 1e-3, 2.0, "collision.d_i");
  in(p.collision.d_s, 0.0, 1.0, "collision.d_s");
  in(p.collision.xi, 1e-3, 100.0, "collision.xi");
  require(p.collision.d_s < p.collision.d_i, "collision.d_s: must be below collision.d_i");
  in(p.relaxation.t_rho, 1e-3, 100.0, "relaxation.t_rho");
  in(p.relaxation.q_low, 1e-6, 1e10, "relaxation.q_low");
  in(p.relaxation.q_high, 1e-6, 1e12, "relaxation.q_high");
  for (int k = 0; k < 6; ++k) in(p.relaxation.bound[k], 0.0, 1e4, "relaxation.bound[" + std::to_string(k) + "]");
  in(p.manipulability.alpha, 0.0, 1e7, "manipulability.alpha");
  require(p.manipulability.order == 1 || p.manipulability.order == 2, "manipulability.order: expected 1 or 2");
  in(p.human.beta, 0.0, 1e7, "human.beta");
  in(p.human.half_angle, 0.0, 89.0, "human.half_angle");
  in(p.singularity.m_slow, 0.0, 1.0, "singularity.m_slow");
  in(p.singularity.m_stop, 0.0, 1.0, "singularity.m_stop");
  require(p.singularity.m_stop < p.singularity.m_slow, "singularity.m_stop: must be below singularity.m_slow");
  in(p.ssm.human_speed, 0.0, 10.0, "ssm.human_speed");
  in(p.ssm.reaction_time, 0.0, 2.0, "ssm.reaction_time");
  in(p.ssm.deceleration, 0.05, 50.0, "ssm.deceleration");
  in(p.ssm.intrusion, 0.0, 2.0, "ssm.intrusion");
  in(p.ssm.uncertainty, 0.0, 1.0, "ssm.uncertainty");
}

const char* status_name(Status status) {
  switch (status) {
    case Status::ok: return "ok";
    case Status::ssm_slowdown: return "ssm_slowdown";
    case Status::protective_stop: return "protective_stop";
    case Status::singularity_slowdown: return "singularity_slowdown";
    case Status::singularity_stop: return "singularity_stop";
    case Status::relaxed: return "relaxed";
    case Status::tracking_only: return "tracking_only";
    case Status::task_scaled: return "task_scaled";
    case Status::stopped: return "stopped";
    case Status::fault_latched: return "fault_latched";
  }
  return "?";
}

Workspace::Workspace(const Robot& robot) {
  const int n = robot.nv(), tasks = robot.tasks(), bodies = robot.bodies();
  state.q = Vector::Zero(n);
  state.ee_position = Matrix3x::Zero(3, tasks);
  state.ee_rotation = Matrix3x::Zero(3, 3 * tasks);
  state.J = ColumnMatrix::Zero(6 * tasks, n);
  state.J_world = ColumnMatrix::Zero(6, n);
  state.capsule_a = Matrix3x::Zero(3, bodies);
  state.capsule_b = Matrix3x::Zero(3, bodies);
  state.Y = ColumnMatrix::Zero(6, n);
  target_positions = reference_positions = Matrix3x::Zero(3, tasks);
  target_rotations = reference_rotations = Matrix3x::Zero(3, 3 * tasks);
  lower = upper = qd = Vector::Zero(n);
  // Z = [qd; δ (6 per end effector); δ_m; δ_h]; rows: tracking, δ_m and δ_h equalities.
  const int size = n + 6 * tasks + 2;
  z = Vector::Zero(size);
  problem.reserve(size, 6 * tasks + 2, QpSolver::kRowChunk);
}

Controller::Controller(std::shared_ptr<const Robot> robot)
    : relaxation(*robot),
      manipulability(robot->nv()),
      ssm(*robot),
      robot_(robot),
      kinematics_(robot),
      workspace_(*robot) {
  terms_ = {&tracking, &joint_limits, &obstacle_avoidance, &relaxation, &manipulability, &gaze, &singularity, &ssm};
}

Parameters Controller::parameters() const {
  return {tracking.values,       joint_limits.values, obstacle_avoidance.values, relaxation.values,
          manipulability.values, gaze.values,         singularity.values,        ssm.values};
}

void Controller::configure(const Parameters& parameters) {
  check(parameters);
  tracking.values = parameters.tracking;
  joint_limits.values = parameters.joint_limits;
  obstacle_avoidance.values = parameters.collision;
  relaxation.values = parameters.relaxation;
  manipulability.values = parameters.manipulability;
  gaze.values = parameters.human;
  singularity.values = parameters.singularity;
  ssm.values = parameters.ssm;
}

void Controller::scene(Period& period) {
  Workspace& ws = workspace_;
  ws.given = period.obstacles;
  ws.scene.assign(*period.obstacles);
  if (period.human != nullptr) {
    const Human& human = *period.human;
    const double horizon = ssm.values.reaction_time;
    for (int k = 0; k < human.parts; ++k) {
      // Each part swept along its own velocity, its radius grown by the spread over the horizon.
      const Vector3 velocity = human.measured ? Vector3(human.part_velocity.col(k)) : Vector3::Zero();
      const double spread = human.measured ? human.part_spread[k] : 0.0;
      ws.scene.add_capsule(human.part_a.col(k), human.part_b.col(k), human.part_radius[k] + spread * horizon, velocity,
                           velocity * horizon);
    }
  }
  period.obstacles = &ws.scene;
}

void Controller::watch_protective(const Period& period, const Separation* watch, ControllerState& state) {
  const KinematicState& s = workspace_.state;
  double clearance = std::numeric_limits<double>::infinity();
  if (period.human != nullptr && s.capsule_a.allFinite() && s.capsule_b.allFinite()) {
    if (watch != nullptr) {
      clearance = watch->clearance(ssm.values);
    } else {  // without monitoring the keep-out distance is the damper's d_s
      const Pairs& person = ssm.pairs(s, *robot_, *period.human);
      clearance = person.distance.head(person.count).minCoeff() - obstacle_avoidance.values.d_s;
    }
  }
  if (clearance <= 0.0) {
    state.protective = true;
    state.clear_time = 0.0;
  } else if (state.protective) {
    state.clear_time = clearance >= kClearMargin ? state.clear_time + period.dt : 0.0;
    state.protective = state.clear_time < kClearDwell - 1e-9;
  }
  state.resume_scale = state.protective ? 0.0 : py_min(state.resume_scale + period.dt / kResumeTime, 1.0);
}

Status Controller::hold(const Period& period) {
  if (!solve(held(period))) workspace_.qd.setZero();
  return Status::protective_stop;
}

Controller::Scales Controller::begin(const Vector& q, Period& period, ControllerState& state) {
  const int n = robot_->nv(), tasks = robot_->tasks();
  // The messages are built only on failure: nothing is allocated in a period.
  if (q.size() != n) throw InvalidInput("q must hold " + std::to_string(n) + " values");
  if (state.previous_qd.size() != n) throw InvalidInput("previous_qd must hold " + std::to_string(n) + " values");
  if (!period.target_positions || period.target_positions->cols() != tasks || !period.target_rotations ||
      period.target_rotations->cols() != 3 * tasks)
    throw InvalidInput("one target per end effector of the robot (" + std::to_string(tasks) + ")");
  if ((period.reference_positions == nullptr) != (period.reference_rotations == nullptr) ||
      (period.reference_positions &&
       (period.reference_positions->cols() != tasks || period.reference_rotations->cols() != 3 * tasks)))
    throw InvalidInput("no reference or one per end effector of the robot (" + std::to_string(tasks) + ")");
  require(period.obstacles != nullptr, "no obstacle list");
  require(period.human == nullptr || (period.human->parts >= 0 && period.human->parts <= Human::kMaxParts),
          "the person has 0 to 9 parts");
  scene(period);
  Workspace& ws = workspace_;
  kinematics_.compute(q, ws.state);
  period.q_weight = tracking.values.q_weight;
  const RobotDescription& description = robot_->description();
  joint_limits.bounds(ws.state, description, period.dt, state.previous_qd, ws.lower, ws.upper);
  for (int j = 0; j < n; ++j)
    if (!std::isfinite(ws.lower[j]) || !std::isfinite(ws.upper[j])) {  // no reading: brake as fast as it may
      const double step = description.a_max[j] * period.dt, previous = nan_to_num(state.previous_qd[j]);
      ws.lower[j] = ws.upper[j] = np_clip(0.0, previous - step, previous + step);
    }
  // The guard slows the trajectory (the caller's clock) and the task itself, so that a hand
  // lagging behind its reference does not keep pulling into the singularity.
  Scales scales;
  scales.guard = std::isfinite(ws.state.m) ? singularity.time_scale(ws.state, description.m_max) : 0.0;
  period.qd_lower = &ws.lower;
  period.qd_upper = &ws.upper;
  period.qd_previous = &state.previous_qd;
  period.task_scale = period.task_scale * scales.guard;
  // Speed and separation monitoring slows the task and the clock the same way, from what the
  // task asks of the arm near the person; its rows keep each pair's approach within v_max.
  const Separation* watch = ssm.monitor(ws.state, *robot_, period);
  if (watch != nullptr) scales.monitor = ssm.time_scale(*watch, ws.state, period, state.previous_ssm_scale);
  watch_protective(period, watch, state);
  scales.alone = period.task_scale;
  period.task_scale = period.task_scale * scales.monitor * state.resume_scale;
  period.separation = watch;
  return scales;
}

Status Controller::step(const Vector& q, Period period, ControllerState& state) {
  Workspace& ws = workspace_;
  Scales scales = begin(q, period, state);
  Status status;
  if (state.latched) {
    status = Status::fault_latched;
    ws.qd.setZero();
    ws.info.clear();
  } else if (state.protective) {
    status = hold(period);
  } else {
    status = fallback_ladder(period, scales.alone, state);
  }
  // Solver tolerances are not limits; braking to rest is "0 clipped to the box".
  for (int j = 0; j < robot_->nv(); ++j) ws.qd[j] = np_min(np_max(ws.qd[j], ws.lower[j]), ws.upper[j]);
  state.stopped_periods = status == Status::stopped ? state.stopped_periods + 1 : 0;
  state.latched = state.latched || state.stopped_periods >= kLatchPeriods;
  if (status == Status::protective_stop)
    scales.guard = 0.0;  // the trajectory's clock stops where it is
  else if (status == Status::ok && scales.monitor * state.resume_scale < 1.0)
    status = Status::ssm_slowdown;
  else if (status == Status::ok && scales.guard < 1.0)
    status = scales.guard == 0.0 ? Status::singularity_stop : Status::singularity_slowdown;
  state.previous_qd = ws.qd;
  state.previous_ssm_scale = ws.ssm_scale = scales.monitor;
  ws.time_scale = scales.guard * scales.monitor * state.resume_scale;
  return status;
}

const KinematicState& Controller::kinematics(const Vector& q) {
  require(q.size() == robot_->nv(), "q must hold one value per joint");
  kinematics_.compute(q, workspace_.state);
  return workspace_.state;
}

bool Controller::assemble(const Vector& q, Period period, const ControllerState& state, int rung) {
  const int rungs = static_cast<int>(kFallbacks.size());
  require(rung >= 0 && rung <= rungs, "rung must be 0 to 5");
  ControllerState carried = state;
  begin(q, period, carried);
  return build(rung == rungs ? held(period) : on_rung(period, kFallbacks[rung]));
}

Status Controller::fallback_ladder(const Period& period, double alone_scale, ControllerState& state) {
  for (const Rung& rung : kFallbacks) {
    if (solve(on_rung(period, rung))) return rung.status;
    const bool person_in_qp = period.separation != nullptr || obstacle_avoidance.rows_from(workspace_.given->count);
    if (rung.status == Status::ok && period.human != nullptr && person_in_qp) {
      // Failed only because of the person (it solves without their body among the obstacles,
      // monitoring's rows and scale): the person stops the robot. A person who shapes none of
      // the QP's rows cannot have made it fail: the ladder goes on.
      Period alone = period;
      alone.obstacles = workspace_.given;
      alone.separation = nullptr;
      alone.task_scale = alone_scale;
      if (solve(alone)) {
        state.protective = true;
        state.clear_time = 0.0;
        state.resume_scale = 0.0;
        return hold(period);
      }
    }
  }
  workspace_.qd.setZero();
  return Status::stopped;
}

bool Controller::build(const Period& period) {
  Workspace& ws = workspace_;
  Layout layout(robot_->nv());
  for (Term* term : terms_) term->reserve(period, layout);
  ws.info.clear();
  TermContext context{ws.state, kinematics_};
  std::array<Rows, 8> rows;
  int equalities = 0, inequalities = 0;
  for (size_t i = 0; i < terms_.size(); ++i) {
    rows[i] = terms_[i]->prepare(context, period);
    equalities += rows[i].equalities;
    inequalities += rows[i].inequalities;
  }
  ws.problem.start(layout.size(), equalities, inequalities);
  int equality_row = 0, inequality_row = 0;
  for (size_t i = 0; i < terms_.size(); ++i) {
    QpBlock block(ws.problem, layout, equality_row, rows[i].equalities, inequality_row, rows[i].inequalities, ws.info);
    if (!terms_[i]->block(context, period, block)) {
      ws.info.clear();
      return false;
    }
    equality_row += rows[i].equalities;
    inequality_row += rows[i].inequalities;
  }
  return true;
}

bool Controller::solve(const Period& period) {
  Workspace& ws = workspace_;
  if (!build(period) || !ws.problem.finite()) return false;
  bool solved = false;
  try {
    solved = ws.solver.solve(ws.problem, ws.z);
  } catch (const std::exception&) {  // as solver/controller.py catches what ProxQP raises
    return false;
  }
  const auto z = ws.z.head(ws.problem.size());
  if (!solved || !z.allFinite() || ws.problem.violation(z) > kFeasibilityTolerance) return false;
  ws.qd = z.head(robot_->nv());
  return true;
}

}  // namespace cobot
