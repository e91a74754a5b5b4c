#include "mujoco_plant.hpp"

#include <array>
#include <cstdio>
#include <string>

namespace cobot {

namespace {

// mjtWarning's names, as solver/plant.py reports them.
constexpr std::array<const char*, mjNWARNING> kWarnings = {
    "mjWARN_INERTIA", "mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL", "mjWARN_BADQPOS",
    "mjWARN_BADQVEL", "mjWARN_BADQACC",     "mjWARN_BADCTRL",
};

bool finite(const mjtNum* values, int count) {
  for (int i = 0; i < count; ++i)
    if (!std::isfinite(values[i])) return false;
  return true;
}

}  // namespace

MujocoPlant::MujocoPlant(const mjModel* model, const mjData* data, MujocoPlantSettings settings, const Vector& q0)
    : settings_(std::move(settings)),
      n_(static_cast<int>(q0.size())),
      random_(settings_.seed),
      normal_(0.0, settings_.noise_sigma > 0 ? settings_.noise_sigma : 1.0) {
  require(model != nullptr && data != nullptr, "the plant needs a MuJoCo model and its data");
  require(model->nq == n_ && model->nv == n_ && model->nu == 2 * n_,
          "the MuJoCo model must have one hinge and two actuators (position, velocity) per joint of q0");
  require(settings_.substeps >= 1 && settings_.dt > 0.0, "substeps must be 1 or more and dt positive");
  require(settings_.latency_steps >= 0, "latency_steps must be 0 or more");
  require(settings_.noise.cols() == n_, "noise must hold one column per joint");
  require(settings_.noise_sigma >= 0.0, "noise_sigma must be 0 or more");
  const int moving = static_cast<int>(settings_.moving_mocap.size());
  require(settings_.moving_center.cols() == moving && settings_.moving_velocity.cols() == moving,
          "one centre and one velocity per moving obstacle");
  const auto check_mocap = [model](const std::vector<int>& bodies, const char* what) {
    for (int mocap : bodies) require(mocap >= 0 && mocap < model->nmocap, what);
  };
  check_mocap(settings_.moving_mocap, "moving_mocap: a mocap body of the model");
  check_mocap(settings_.part_mocap, "part_mocap: a mocap body of the model");
  check_mocap(settings_.obstacle_mocap, "obstacle_mocap: a mocap body of the model");
  is_robot_.assign(model->ngeom, 0);
  for (int geom : settings_.robot_geoms) {
    require(geom >= 0 && geom < model->ngeom, "robot_geoms: a geom of the model");
    is_robot_[geom] = 1;
  }
  model_ = mj_copyModel(nullptr, model);
  data_ = model_ != nullptr ? mj_copyData(nullptr, model_, data) : nullptr;
  if (data_ == nullptr) {
    mj_deleteModel(model_);
    throw std::bad_alloc();
  }
  timestep_ = settings_.dt / settings_.substeps;
  in_flight_ = Matrix::Zero(n_, settings_.latency_steps + 1);
  applied_ = Vector::Zero(n_);
  q_command_ = target_ = estimate_ = estimated_target_ = q0;
  reading_ = joints_ = q_ = Vector::Zero(n_);
}

MujocoPlant::~MujocoPlant() {
  mj_deleteData(data_);
  mj_deleteModel(model_);
}

const Vector& MujocoPlant::read() {
  const bool given = reads_ < settings_.noise.rows();
  for (int j = 0; j < n_; ++j) {
    const double noise = given ? settings_.noise(reads_, j) : settings_.noise_sigma > 0 ? normal_(random_) : 0.0;
    reading_[j] = data_->qpos[j] + noise;
  }
  ++reads_;
  return reading_;
}

const Vector& MujocoPlant::q() {
  for (int j = 0; j < n_; ++j) q_[j] = data_->qpos[j];
  return q_;
}

void MujocoPlant::place_obstacles(const Obstacles& obstacles) {
  const int count = static_cast<int>(settings_.obstacle_mocap.size());
  require(obstacles.count >= count, "the plant's obstacles come first in the scene");
  for (int i = 0; i < count; ++i) {
    mjtNum* position = data_->mocap_pos + 3 * settings_.obstacle_mocap[i];
    for (int axis = 0; axis < 3; ++axis) position[axis] = obstacles.center(axis, i);
  }
}

const Vector& MujocoPlant::controller_joints(const Vector& reading) {
  const Vector predicted = estimate_ + (target_ - estimated_target_);
  estimate_ = predicted + settings_.gain * (reading - predicted);
  estimated_target_ = target_;
  joints_ = estimate_ + (q_command_ - target_);
  return joints_;
}

Contact MujocoPlant::advance(const Vector& qd, const Human* start, const Human* end) {
  require(qd.size() == n_, "qd must hold one value per joint");
  require((start == nullptr) == (end == nullptr) &&
              (start == nullptr ||
               (start->parts == static_cast<int>(settings_.part_mocap.size()) && end->parts == start->parts)),
          "the person at the period's start and end, one mocap body per part");
  q_command_ = q_command_ + settings_.dt * qd;
  const int parts = start != nullptr ? start->parts : 0;
  const bool moving_person = parts > 0 && (start->part_a.leftCols(parts) != end->part_a.leftCols(parts) ||
                                           start->part_b.leftCols(parts) != end->part_b.leftCols(parts));
  const bool moving = moving_person || !settings_.moving_mocap.empty();
  const int line = settings_.latency_steps + 1;
  Contact contact;
  for (int step = 0; step < settings_.substeps; ++step) {
    // The newest command enters the line; the one that leaves it, latency later, is what the
    // servos follow.
    in_flight_.col((oldest_ + in_line_) % line) = qd;
    ++in_line_;
    if (in_line_ > settings_.latency_steps) {
      applied_ = in_flight_.col(oldest_);
      oldest_ = (oldest_ + 1) % line;
      --in_line_;
    }
    target_ = target_ + timestep_ * applied_;
    for (int j = 0; j < n_; ++j) {
      data_->ctrl[2 * j] = target_[j];
      data_->ctrl[2 * j + 1] = applied_[j];
    }
    const double fraction = static_cast<double>(step + 1) / settings_.substeps;
    if (moving) place_world(time_ + fraction * settings_.dt, moving_person ? start : nullptr, end, fraction);
    mj_step(model_, data_);
    if (data_->ncon > 0) {
      const Contact now = largest_contact();
      if (now.force > contact.force) contact = now;
    }
  }
  check();
  time_ += settings_.dt;
  return contact;
}

void MujocoPlant::place_world(double t, const Human* start, const Human* end, double fraction) {
  for (size_t i = 0; i < settings_.moving_mocap.size(); ++i) {
    mjtNum* position = data_->mocap_pos + 3 * settings_.moving_mocap[i];
    for (int axis = 0; axis < 3; ++axis)
      position[axis] = settings_.moving_center(axis, i) + t * settings_.moving_velocity(axis, i);
  }
  if (start == nullptr) return;
  // The parts' ends move on straight lines between periods; a part translates, so only its
  // centre changes (the compiled run's person translates as a whole).
  for (int k = 0; k < start->parts; ++k) {
    const Vector3 a = start->part_a.col(k) + fraction * (end->part_a.col(k) - start->part_a.col(k));
    const Vector3 b = start->part_b.col(k) + fraction * (end->part_b.col(k) - start->part_b.col(k));
    const Vector3 centre = (a + b) / 2;
    mjtNum* position = data_->mocap_pos + 3 * settings_.part_mocap[k];
    for (int axis = 0; axis < 3; ++axis) position[axis] = centre[axis];
  }
}

Contact MujocoPlant::largest_contact() const {
  // The total force on each touched thing, in the order first touched (at most one per geom).
  std::array<int, 64> touched;
  std::array<Vector3, 64> totals;
  int count = 0;
  mjtNum wrench[6];
  for (int i = 0; i < data_->ncon; ++i) {
    const mjContact& c = data_->contact[i];
    if (c.geom[0] < 0 || c.geom[1] < 0) continue;
    const bool robot_first = is_robot_[c.geom[0]] != 0;
    if (robot_first == (is_robot_[c.geom[1]] != 0)) continue;
    mj_contactForce(model_, data_, i, wrench);
    // The contact frame's rows are its axes in world coordinates, the normal first.
    Vector3 force = Vector3::Zero();
    for (int r = 0; r < 3; ++r)
      for (int axis = 0; axis < 3; ++axis) force[axis] += c.frame[3 * r + axis] * wrench[r];
    const int other = robot_first ? c.geom[1] : c.geom[0];
    int slot = 0;
    while (slot < count && touched[slot] != other) ++slot;
    if (slot == count) {
      if (count == static_cast<int>(touched.size())) continue;  // more things touched at once than any scene has
      touched[count] = other;
      totals[count++] = Vector3::Zero();
    }
    totals[slot] += force;
  }
  Contact largest;
  double best = -1.0;
  for (int slot = 0; slot < count; ++slot) {
    const double norm = totals[slot].norm();
    if (norm > best) {
      best = norm;
      largest = {norm, touched[slot]};
    }
  }
  return largest;
}

void MujocoPlant::check() const {
  std::string names;
  for (int w = 0; w < mjNWARNING; ++w)
    if (data_->warning[w].number > 0) names += (names.empty() ? "" : ", ") + std::string(kWarnings[w]);
  if (names.empty() && finite(data_->qpos, model_->nq) && finite(data_->qvel, model_->nv)) return;
  char message[160];
  std::snprintf(message, sizeof message, "the plant's physics went unstable at t = %.3f s (%s)", data_->time,
                names.empty() ? "a non-finite state" : names.c_str());
  throw PlantFailure(message);
}

}  // namespace cobot
