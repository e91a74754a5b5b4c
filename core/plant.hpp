// The plant an offline run drives (docs/method.md §15): what the controller's commands move and
// what its joints are read from. run() (run.hpp) takes one, or none for the kinematic plant
// (q += T·qd). The MuJoCo plant (core/plant/mujoco_plant.hpp) is the one implementation; it lives
// in its own library so that cobot_core links no physics engine.
#pragma once

#include "geometry.hpp"
#include "terms/term.hpp"

namespace cobot {

// The largest contact of one period between the robot and anything else: its total force on the
// touched thing [N] (0 without a contact) and that thing (an id of the plant's, -1 for none).
struct Contact {
  double force = 0.0;
  int touched = -1;
};

class Plant {
 public:
  virtual ~Plant() = default;
  // The joints as the encoders give them now [rad].
  virtual const Vector& read() = 0;
  // What the controller works from, given this period's ``reading`` [rad].
  virtual const Vector& controller_joints(const Vector& reading) = 0;
  // The commands integrated as sent so far [rad].
  virtual const Vector& q_command() const = 0;
  // The joints as they are, without the encoders' noise [rad].
  virtual const Vector& q() = 0;
  // How many of the person's parts the plant moves (advance's start and end have as many).
  virtual int parts() const = 0;
  // Puts the obstacles where ``obstacles`` has them now (the live session's scene, its first
  // obstacles the ones the plant was built with, in their order).
  virtual void place_obstacles(const Obstacles& obstacles) = 0;
  // Sends ``qd`` [rad/s] for one period and runs it, the person (null: none) moving from ``start``
  // to ``end`` over it; the period's largest contact. Raises PlantFailure when the physics fails.
  virtual Contact advance(const Vector& qd, const Human* start, const Human* end) = 0;
};

// The plant's physics went unstable (solver.errors.PlantError in Python).
class PlantFailure : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace cobot
