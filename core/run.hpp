// A whole offline run (solver/runner.py's run, docs/scenarios.md's result): every period of the
// follower, and the metrics of runner.measure at each: the first end effector's position, the
// manipulability, the gaze distance, the obstacle distance, the separation from the person, the
// protective distance and the view angle. solver/compiled.py says when the core runs a whole run; the rows come back as
// arrays.
#pragma once

#include <vector>

#include "follower.hpp"
#include "plant.hpp"

namespace cobot {

// What a run sees besides the robot: the obstacles, each moving at its own velocity (a += v·dt a
// period, as runner.run moves them), and the person as runner.human_of gives them at k·dt: where
// they are at t = 0 translated by ``offsets.col(k)`` (eyes and parts), at the velocity
// ``velocities.col(k)`` when it is measured. Each period's controller sweeps their parts for the
// damper and monitors them (Controller::scene, SpeedSeparation::monitor), as the period of
// solver/compiled.py does.
struct Scene {
  Obstacles obstacles;
  Human human;  // at t = 0
  bool has_human = false;
  Matrix3x offsets, velocities;  // (3, N + 1) with a person
};

// The result's rows: N + 1 each (N periods and the configuration they end in), or N for what a
// period solves. A metric without its object (no obstacle, no person) is not filled.
struct Run {
  Vector t;                         // k·dt [s]
  Matrix q, qd;                     // (N + 1, n); the last qd is 0
  Matrix ee_position;               // (N + 1, 3) the first end effector [m]
  Matrix ref_position;              // (N + 1, 3) its r(t) at the trajectories' clock [m]
  Matrix ref_orientation;           // (N + 1, 4) w, x, y, z
  Vector manipulability;            // (N + 1) m of the first end effector
  Vector gaze_distance;             // (N + 1) d_h [m], with a person
  Vector min_obstacle_distance;     // (N + 1) [m], with obstacles
  Vector human_separation;          // (N + 1) S: the smallest robot–person distance [m], with a person
  Vector protective_distance;       // (N + 1) S_p at the closest pair under the row's qd [m], while monitoring
  Vector view_angle;                // (N + 1) [degrees], with a person
  Vector speed_scale;               // (N) the step's time scale
  Vector solve_time_us;             // (N) each period: the trajectories' samples and the step [µs]
  std::vector<Status> status;       // (N)
  int hessian_clipped_periods = 0;  // periods in which the second-order term clipped an eigenvalue
  // On a plant (none for the kinematic one):
  Matrix q_command;              // (N + 1, n) the commands integrated as sent, before the period's [rad]
  Vector contact_force;          // (N + 1) the period's largest contact force [N]; the last 0
  Eigen::VectorXi contact_with;  // (N + 1) what it touched (the plant's id), or -1
};

// ``steps`` periods of ``dt`` from rest at ``q0`` (the last one solves nothing: its row is the
// configuration the run ends in, with qd = 0); the controller's state (the monitor's previous
// scale among it) carries from period to period. On a ``plant`` (null: the kinematic one, q +=
// T·qd) each period's command drives the plant for the period, as solver/runner.py's reference
// drives solver/plant.py's: the rows' q are the joints read, the controller works from
// plant.controller_joints of them and the metrics are those of the joints read. Raises
// InvalidInput for sizes that do not fit, PlantFailure when the plant's physics fails.
Run run(Controller& controller, const Follower& follower, const Vector& q0, double dt, int steps, Scene scene,
        Plant* plant = nullptr);

}  // namespace cobot
