#include "live_loop.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>

namespace cobot {

namespace {

using Clock = std::chrono::steady_clock;

constexpr int kFifoPriority = 50;  // SCHED_FIFO priority when the process may use it
constexpr int kNiceness = -10;     // else the thread's nice value when the OS allows it (app/loop.py's)

// The angle between the gaze and the direction from the eyes to ``p`` [degrees] (docs/method.md
// §8), as solver/geometry.py's view_angle.
double view_angle(const Vector3& p, const Vector3& eye, const Vector3& gaze) {
  const Vector3 u = gaze / std::sqrt(gaze.dot(gaze)), w = p - eye;
  const double along = w.dot(u);
  const Vector3 radial = w - along * u;
  return std::atan2(std::sqrt(radial.dot(radial)), along) * 180.0 / M_PI;
}

template <class Values>
void put(double* out, const Values& values) {  // row by row
  using Rows = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<Rows>(out, values.rows(), values.cols()) = values;
}

// The smallest distance of the pairs; NaN without one.
double min_distance(const Pairs& pairs) {
  double distance = kNaN;
  for (int k = 0; k < pairs.count; ++k)
    if (!(pairs.distance[k] >= distance)) distance = pairs.distance[k];
  return distance;
}

}  // namespace

LiveLoop::LiveLoop(std::shared_ptr<const Robot> robot, double dt, double spin)
    : robot_(robot),
      dt_(dt),
      period_(std::chrono::nanoseconds(static_cast<std::int64_t>(dt * 1e9))),
      spin_(std::chrono::nanoseconds(static_cast<std::int64_t>(spin * 1e9))),
      controller_(robot),
      row_layout_(robot->nv()),
      row_(row_layout_.layout.size(), kNaN),
      rows_(static_cast<size_t>(kRows) * row_layout_.layout.size()),
      starts_(new std::atomic<std::int64_t>[kTimings]) {
  require(std::isfinite(dt) && dt > 0, "dt: expected a positive period [s]");
  require(std::isfinite(spin) && spin >= 0 && spin < dt, "spin: expected 0 ≤ spin < dt [s]");
  require(robot->tasks() == 1, "the live loop drives one hand");
  inputs_.parameters = controller_.parameters();
}

LiveLoop::~LiveLoop() { stop(); }

std::unique_lock<std::mutex> LiveLoop::inputs(LiveInputs*& inputs) {
  std::unique_lock<std::mutex> lock(inputs_mutex_);
  inputs = &inputs_;
  return lock;
}

void LiveLoop::start() {
  require(!thread_.joinable(), "the live loop runs already");
  stopping_ = false;
  thread_ = std::thread([this] { run(); });
}

void LiveLoop::stop() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

void LiveLoop::run() {
  // Above the machine's other work where the OS allows it: real-time FIFO scheduling (root or
  // CAP_SYS_NICE), else a raised priority; and a timer slack of 1 ns, so that a sleep ends at its
  // deadline rather than up to 50 µs later (Linux's default slack).
  prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL);
  sched_param fifo{};
  fifo.sched_priority = kFifoPriority;
  if (pthread_setschedparam(pthread_self(), SCHED_FIFO, &fifo) == 0)
    scheduling_ = "fifo";
  else if (setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), kNiceness) == 0)
    scheduling_ = "nice";
  auto deadline = Clock::now();
  while (!stopping_) {
    const auto start = Clock::now();
    const std::int64_t periods = periods_.load(std::memory_order_relaxed);
    starts_[periods % kTimings].store(start.time_since_epoch().count(), std::memory_order_relaxed);
    periods_.store(periods + 1, std::memory_order_release);
    if (start - deadline >= period_) missed_.fetch_add(1);  // began after the next period's deadline
    try {
      period();
    } catch (...) {  // never: a period raises for wrong sizes only, which the bindings check
      faults_.fetch_add(1);
    }
    deadline += period_;
    const auto now = Clock::now();
    if (now > deadline + kMaxCatchUp * period_) {  // held up for long: drop the deadlines missed
      overruns_.fetch_add(1);
      missed_.fetch_add((now - deadline) / period_);
      deadline = now;
      continue;
    }
    if (spin_.count() > 0) {
      std::this_thread::sleep_until(deadline - spin_);
      while (Clock::now() < deadline) {
      }
    } else {
      std::this_thread::sleep_until(deadline);
    }
  }
}

void LiveLoop::run_periods(int periods) {
  require(!thread_.joinable(), "run_periods: the live loop's thread runs");
  for (int k = 0; k < periods; ++k) period();
}

void LiveLoop::take_inputs() {
  // Python holds the mailbox for a copy at most; should it hold it now, the changes wait a period.
  std::unique_lock<std::mutex> lock(inputs_mutex_, std::try_to_lock);
  if (!lock.owns_lock()) return;
  LiveInputs& in = inputs_;
  if (in.parameters_changed) {
    controller_.configure(in.parameters);  // checked when written
    in.parameters_changed = false;
  }
  if (in.scene_changed) {
    obstacles_.assign(in.obstacles);
    has_human_ = in.human;
    human_ = {in.eye, in.gaze};
    human_.set_parts(in.parts);  // checked when written
    person_.count = 0;
    for (int k = 0; k < human_.parts; ++k) {
      person_.add_capsule(human_.part_a.col(k), human_.part_b.col(k), human_.part_radius[k], Vector3::Zero(),
                          Vector3::Zero());
    }
    human_.measured = in.measured;
    human_.uncertainty = in.uncertainty;
    in.scene_changed = false;
  }
  if (in.plant_changed) {
    plant_ = std::move(in.plant);  // the plant it replaces is freed here, on the loop's thread
    in.plant.reset();
    in.plant_changed = false;
    if (plant_) reading_ = plant_->read();
    plant_person_.parts = 0;
  }
  if (in.loop_mode_changed) {
    back_and_forth_ = in.back_and_forth;
    in.loop_mode_changed = false;
  }
  if (in.motion_changed) {
    if (in.state) {
      state_ = *in.state;
      sim_time_ = in.sim_time;
      in.state.reset();
    }
    if (in.trajectory) {
      trajectory_ = std::move(in.trajectory);
      in.trajectory.reset();
      follower_.emplace(std::vector<Trajectory>{*trajectory_});
      state_.clock = in.leg_time;
      goal_mode_ = in.goal_mode;
      legs_ = 0;
    }
    running_ = in.running;
    steps_ += in.steps;
    in.steps = 0;
    motion_sequence_ = in.motion_sequence;
    in.motion_changed = false;
  }
}

void LiveLoop::period() {
  take_inputs();
  if (!follower_ || (!running_ && steps_ == 0)) return publish_status();
  if (!running_) --steps_;
  // At the end of a leg of the trajectory: back along it, or stop (app/session.py's loop modes).
  if (!goal_mode_ && state_.clock >= trajectory_->duration() - 1e-9) {
    if (!back_and_forth_) {
      running_ = false;
      return publish_status();
    }
    trajectory_ = trajectory_->reversed();
    follower_.emplace(std::vector<Trajectory>{*trajectory_});
    state_.clock = 0.0;
    ++legs_;
  }
  // On a plant the controller works from the joints read and estimated (docs/method.md §15).
  if (plant_) state_.q = plant_->controller_joints(reading_);
  const auto start = Clock::now();
  const Status status = follower_->step(controller_, state_, dt_, obstacles_, has_human_ ? &human_ : nullptr);
  const double solve_time_us = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
  const Contact contact = plant_ ? drive_plant() : Contact();
  state_.clock = std::min(state_.clock, trajectory_->duration());
  sim_time_ += dt_;
  measure(status, solve_time_us, contact);
  publish_row();
}

Contact LiveLoop::drive_plant() {
  // The obstacles where the scene has them, the person's parts moving from where the plant last
  // put them to where they are now (while the person is seen), one period of the command; the
  // configuration is then the simulated joints (app/session/plant.py's _advance_plant).
  plant_->place_obstacles(obstacles_);
  const bool person = human_.parts > 0 && human_.parts == plant_->parts();
  const Human* end = person ? &human_ : nullptr;
  const Human* begin = person && plant_person_.parts == human_.parts ? &plant_person_ : end;
  const Contact contact = plant_->advance(controller_.workspace().qd, begin, end);
  if (person) plant_person_ = human_;
  state_.q = plant_->q();
  reading_ = plant_->read();
  return contact;
}

void LiveLoop::measure(Status status, double solve_time_us, const Contact& contact) {
  // The state's metrics at the new configuration, as app/session.py's _measure.
  const KinematicState& measured = controller_.kinematics(state_.q);
  const Vector3 p_ee = measured.ee_position.col(0);
  const Matrix3 R_ee = measured.ee_rotation.leftCols<3>();
  trajectory_->sample(state_.clock, reference_);
  const HumanAwarenessParameters& gaze_values = controller_.gaze.values;
  const GazePoint gaze = closest_gaze_point(p_ee, human_.eye, human_.gaze, gaze_values.model, gaze_values.half_angle);
  capsule_pairs(measured.capsule_a, measured.capsule_b, robot_->description().capsule_radii, obstacles_, kInfinity,
                pairs_);
  const double obstacle_distance = min_distance(pairs_);
  // While monitoring runs, its S and S_p at the period's configuration (app/session.py's
  // _measure); else S at the new one, against the person's parts where they are.
  const Workspace& ws = controller_.workspace();
  const Separation* watch = ws.info.separation;
  double separation = kNaN, protective = kNaN;
  Vector3 robot_point = Vector3::Constant(kNaN), person_point = Vector3::Constant(kNaN);
  if (watch != nullptr) {
    const int closest = watch->closest;
    separation = watch->pairs.distance[closest];
    protective = protective_distance(watch->rows.row(closest).dot(ws.qd), watch->human_speed[closest],
                                     controller_.ssm.values, watch->estimated);
    robot_point = watch->pairs.p_robot.col(closest);
    person_point = watch->pairs.p_obstacle.col(closest);
  } else if (has_human_) {
    capsule_pairs(measured.capsule_a, measured.capsule_b, robot_->description().capsule_radii, person_, kInfinity,
                  pairs_);
    separation = min_distance(pairs_);
  }
  const LiveRow& f = row_layout_;
  double* row = row_.data();
  row[f.sequence] = static_cast<double>(motion_sequence_);
  row[f.legs] = static_cast<double>(legs_);
  row[f.running] = running_;
  row[f.t] = sim_time_;
  row[f.leg_time] = state_.clock;
  row[f.status] = static_cast<double>(status);
  row[f.time_scale] = state_.pace;
  row[f.solve_time_us] = solve_time_us;
  row[f.stopped_periods] = state_.controller.stopped_periods;
  row[f.latched] = state_.controller.latched;
  row[f.m_ratio] = measured.m / robot_->description().m_max;
  row[f.gaze_distance] = gaze.distance;
  row[f.view_angle] = view_angle(p_ee, human_.eye, human_.gaze);
  row[f.obstacle_distance] = obstacle_distance;
  row[f.deviation] = (p_ee - reference_.translation).norm();
  row[f.separation] = separation;
  row[f.protective_distance] = protective;
  row[f.ssm_scale] = state_.controller.previous_ssm_scale;
  put(row + f.p_ee, p_ee.transpose());
  put(row + f.R_ee, R_ee);
  put(row + f.reference_position, reference_.translation.transpose());
  put(row + f.reference_rotation, reference_.rotation);
  put(row + f.gaze_point, gaze.point.transpose());
  put(row + f.robot_point, robot_point.transpose());
  put(row + f.person_point, person_point.transpose());
  row[f.protective] = state_.controller.protective;
  row[f.clear_time] = state_.controller.clear_time;
  row[f.resume_scale] = state_.controller.resume_scale;
  put(row + f.q, state_.q.transpose());
  put(row + f.qd, ws.qd.transpose());
  put(row + f.q_command, (plant_ ? plant_->q_command() : state_.q).transpose());
  row[f.contact_force] = contact.force;
  row[f.contact_with] = contact.touched;
}

void LiveLoop::publish_row() {
  const std::int64_t written = written_.load(std::memory_order_relaxed);
  if (written - read_.load(std::memory_order_acquire) >= kRows) {
    dropped_.fetch_add(1);  // Python has not read for kRows periods: the new row is lost, not an unread one
  } else {
    std::copy(row_.begin(), row_.end(), rows_.begin() + (written % kRows) * row_.size());
    written_.store(written + 1, std::memory_order_release);
  }
  publish_status();
}

void LiveLoop::publish_status() {
  const std::uint64_t version = status_version_.load(std::memory_order_relaxed);
  status_version_.store(version + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  status_sequence_.store(motion_sequence_, std::memory_order_relaxed);
  status_legs_.store(legs_, std::memory_order_relaxed);
  status_running_.store(running_, std::memory_order_relaxed);
  status_version_.store(version + 2, std::memory_order_release);
}

LiveStatus LiveLoop::take_rows(std::vector<double>& rows, std::int64_t& dropped) {
  std::lock_guard<std::mutex> lock(reader_mutex_);
  LiveStatus status;
  for (;;) {
    const std::uint64_t before = status_version_.load(std::memory_order_acquire);
    status = {status_sequence_.load(std::memory_order_relaxed), status_legs_.load(std::memory_order_relaxed),
              status_running_.load(std::memory_order_relaxed)};
    std::atomic_thread_fence(std::memory_order_acquire);
    if (before % 2 == 0 && before == status_version_.load(std::memory_order_relaxed)) break;
  }
  const std::int64_t read = read_.load(std::memory_order_relaxed), written = written_.load(std::memory_order_acquire);
  const size_t width = row_.size();
  rows.resize((written - read) * width);
  for (std::int64_t k = read; k < written; ++k)
    std::copy_n(rows_.begin() + (k % kRows) * width, width, rows.begin() + (k - read) * width);
  read_.store(written, std::memory_order_release);
  dropped = dropped_.load();
  return status;
}

LiveTimings LiveLoop::timings(int count, std::vector<double>& starts) const {
  const std::int64_t periods = periods_.load(std::memory_order_acquire);
  // The loop overwrites a start kTimings periods later: the last kTimings / 2 are safe to copy.
  const std::int64_t n = std::min<std::int64_t>({count, periods, kTimings / 2});
  starts.resize(n);
  for (std::int64_t k = 0; k < n; ++k)
    starts[k] = 1e-9 * static_cast<double>(starts_[(periods - n + k) % kTimings].load(std::memory_order_relaxed));
  LiveTimings result;
  result.periods = periods;
  result.missed = missed_.load();
  result.overruns = overruns_.load();
  result.faults = faults_.load();
  return result;
}

}  // namespace cobot
