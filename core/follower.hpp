// Following trajectories one period at a time, as solver/runner.py's run does it.
//
// Every end effector follows its own trajectory (the same path from its own start pose) on one
// clock, the trajectories' own: it advances by pace·dt a period, where the pace is the time scale
// the controller returned the period before (1 unless the singularity guard slows the task,
// docs/method.md §11). One period:
//
//   r(t + T) = trajectory.sample(clock + pace·dt), r(t) = trajectory.sample(clock) for every end
//   effector, into the controller's workspace; the controller's step from q (docs/method.md §12);
//   q += dt·qd; clock += pace·dt; pace = the step's time scale.
//
// The caller owns the FollowerState (a plain struct: the offline run keeps one on its stack, the
// live loop one for its session) and the obstacles and person of each period. A period allocates
// nothing of its own (ProxQP does: controller.hpp's Workspace). A new path (another goal, the way back) is a new
// Follower; the state's clock is the caller's to reset.
#pragma once

#include <vector>

#include "controller.hpp"
#include "trajectory.hpp"

namespace cobot {

// What a follower carries from one period to the next.
struct FollowerState {
  Vector q;            // the configuration [rad]
  double clock = 0.0;  // the trajectories' own time [s]
  double pace = 1.0;   // how far the clock advances next period, in periods (the last time scale)
  ControllerState controller;

  // At rest at ``q``, at the trajectories' start.
  static FollowerState at_rest(const Vector& q);
};

class Follower {
 public:
  // One trajectory per end effector of the robot, in the order of its frames; all of one
  // duration (T_f of the period is the first one's). Raises InvalidInput without one.
  explicit Follower(std::vector<Trajectory> trajectories);

  const std::vector<Trajectory>& trajectories() const { return trajectories_; }

  // One period of ``dt`` seconds with ``obstacles`` and ``human`` (none when null): the step's
  // status, its command in controller.workspace().qd and the kinematics at the period's q in
  // controller.workspace().state; ``state`` advanced. Raises InvalidInput for a trajectory count
  // or a q size that does not fit the controller's robot, or a dt that is not positive.
  Status step(Controller& controller, FollowerState& state, double dt, const Obstacles& obstacles,
              const Human* human) const;

 private:
  std::vector<Trajectory> trajectories_;
};

}  // namespace cobot
