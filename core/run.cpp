#include "run.hpp"

#include <chrono>

namespace cobot {

namespace {

// The smallest distance over the pairs: NaN propagates as np.min's does; +∞ when there is none.
double smallest(const Pairs& pairs) {
  double d = std::numeric_limits<double>::infinity();
  for (int k = 0; k < pairs.count; ++k) d = np_min(d, pairs.distance[k]);
  return d;
}

// The angle between the gaze and the direction from the eyes to ``p`` [degrees, 0…180]
// (docs/method.md §8), as solver/geometry.py's view_angle.
double view_angle(const Vector3& p, const Vector3& eye, const Vector3& gaze) {
  const Vector3 u = gaze / std::sqrt(gaze.dot(gaze)), w = p - eye;
  const double along = w.dot(u);
  const Vector3 radial = w - along * u;
  return std::atan2(std::sqrt(radial.dot(radial)), along) * (180.0 / EIGEN_PI);
}

// The person of ``scene`` at period ``k`` (runner.human_of at k·dt) into ``moved``.
void place_person(const Scene& scene, int k, Human& moved) {
  const int parts = scene.human.parts;
  const Vector3 offset = scene.offsets.col(k);
  moved.eye = scene.human.eye + offset;
  moved.part_a.leftCols(parts) = scene.human.part_a.leftCols(parts).colwise() + offset;
  moved.part_b.leftCols(parts) = scene.human.part_b.leftCols(parts).colwise() + offset;
  if (scene.human.measured) moved.move_at(scene.velocities.col(k));
}

}  // namespace

Run run(Controller& controller, const Follower& follower, const Vector& q0, double dt, int steps, Scene scene,
        Plant* plant) {
  const Robot& robot = controller.robot();
  const int n = robot.nv(), rows = steps + 1;
  require(q0.size() == n, "q0 must hold one value per joint");
  require(steps >= 0, "steps must be 0 or more");
  require(!scene.has_human || (scene.offsets.cols() == rows && scene.velocities.cols() == rows),
          "the person's offsets and velocities must hold one row per period and one more");
  require(!scene.has_human || (scene.human.parts >= 1 && scene.human.parts <= Human::kMaxParts),
          "the person has 1 to 9 parts");
  Run r;
  r.t.resize(rows);
  r.q.resize(rows, n);
  r.qd.resize(rows, n);
  r.ee_position.resize(rows, 3);
  r.ref_position.resize(rows, 3);
  r.ref_orientation.resize(rows, 4);
  for (Vector* v : {&r.manipulability, &r.gaze_distance, &r.min_obstacle_distance, &r.human_separation,
                    &r.protective_distance, &r.view_angle})
    v->setConstant(rows, kNaN);
  r.speed_scale.resize(steps);
  r.solve_time_us.resize(steps);
  r.status.reserve(steps);
  if (plant != nullptr) {
    r.q_command.resize(rows, n);
    r.contact_force.setZero(rows);
    r.contact_with.setConstant(rows, -1);
  }

  const Workspace& ws = controller.workspace();
  Human moved = scene.human, next = scene.human;  // the person at the period's time, and a period later
  const Human* human = scene.has_human ? &moved : nullptr;
  const HumanAwarenessParameters& gaze = controller.gaze.values;
  const SpeedSeparationParameters& ssm = controller.ssm.values;
  const RobotDescription& description = robot.description();
  FollowerState state = FollowerState::at_rest(q0);
  Vector reading = plant != nullptr ? plant->read() : q0;  // the joints read (a plant's)
  Pairs pairs;
  Pose reference;
  for (int k = 0; k < rows; ++k) {
    r.t[k] = k * dt;
    r.q.row(k) = (plant != nullptr ? reading : state.q).transpose();
    follower.trajectories().front().sample(state.clock, reference);
    if (human) place_person(scene, k, moved);
    if (k < steps) {
      if (plant != nullptr) state.q = plant->controller_joints(reading);
      const auto start = std::chrono::steady_clock::now();
      const Status status = follower.step(controller, state, dt, scene.obstacles, human);
      r.solve_time_us[k] = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
      r.status.push_back(status);
      r.speed_scale[k] = ws.time_scale;
      r.qd.row(k) = ws.qd.transpose();
      r.hessian_clipped_periods += ws.info.hessian_clipped > 0;
      if (plant != nullptr) controller.kinematics(reading);  // the metrics: the joints read, not the estimate
    } else {
      controller.kinematics(plant != nullptr ? reading : state.q);
      r.qd.row(k).setZero();
    }
    // runner.measure at the period's configuration (the step's kinematics, or the last q's)
    const KinematicState& s = ws.state;
    const Vector3 p_ee = s.ee_position.col(0);
    r.ee_position.row(k) = p_ee.transpose();
    r.manipulability[k] = s.m;
    r.ref_position.row(k) = reference.translation.transpose();
    const Eigen::Quaterniond orientation(reference.rotation);
    r.ref_orientation.row(k) << orientation.w(), orientation.x(), orientation.y(), orientation.z();
    if (scene.obstacles.count > 0) {
      capsule_pairs(s.capsule_a, s.capsule_b, description.capsule_radii, scene.obstacles,
                    std::numeric_limits<double>::infinity(), pairs);
      r.min_obstacle_distance[k] = smallest(pairs);
    }
    if (human) {
      const Separation& watch = controller.ssm.separation(s, robot, moved);
      const int closest = watch.closest;
      r.human_separation[k] = watch.pairs.distance[closest];
      if (ssm.enabled)  // Separation.protective under the row's qd
        r.protective_distance[k] = protective_distance(watch.rows.row(closest).dot(r.qd.row(k)),
                                                       watch.human_speed[closest], ssm, watch.estimated);
      r.gaze_distance[k] = closest_gaze_point(p_ee, moved.eye, moved.gaze, gaze.model, gaze.half_angle).distance;
      r.view_angle[k] = view_angle(p_ee, moved.eye, moved.gaze);
    }
    if (plant != nullptr) {  // the command drives the plant for one period
      r.q_command.row(k) = plant->q_command().transpose();
      if (k < steps) {
        if (human) place_person(scene, k + 1, next);
        const Contact contact = plant->advance(r.qd.row(k).transpose(), human, human ? &next : nullptr);
        r.contact_force[k] = contact.force;
        r.contact_with[k] = contact.touched;
        reading = plant->read();
      }
    }
    if (k < steps) {  // the obstacles move at their own velocity, as runner.run moves them
      Obstacles& o = scene.obstacles;
      for (int i = 0; i < o.count; ++i) {
        if (o.velocity.col(i).isZero(0.0)) continue;
        const Vector3 step = o.velocity.col(i) * dt;
        o.a.col(i) += step;
        o.b.col(i) += step;
        o.center.col(i) += step;
      }
    }
  }
  return r;
}

}  // namespace cobot
