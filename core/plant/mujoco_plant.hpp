// The MuJoCo plant stepped in C++ (docs/method.md §15): the same plant as solver/plant.py's
// MujocoPlant, from a copy of its model and data (Python builds them from the robot's URDF).
// Per period: the command enters the line to the servos, each physics step the servos take the
// command that leaves it ``latency_steps`` steps later, integrate it into their joint target and
// follow it; the moving obstacles and the person's parts (mocap bodies) move along; the largest
// robot contact is measured with mj_contactForce. solver/plant.py is the reference;
// tests/test_compiled_runs.py and tests/test_plant_app.py hold the two equal.
#pragma once

#include <mujoco/mujoco.h>

#include <random>
#include <vector>

#include "../plant.hpp"

namespace cobot {

struct MujocoPlantSettings {
  double dt = 0.01;                         // the control period T [s]
  int substeps = 10;                        // physics steps a period, each of dt / substeps
  int latency_steps = 0;                    // physics steps between a command's sending and the servos' taking it
  double gain = 1.0;                        // K of the joint estimate (solver/plant.py's estimate_gain)
  Matrix noise;                             // (reads, n): the encoders' noise of the first readings in turn [rad]
  double noise_sigma = 0;                   // the later readings' noise, drawn with this deviation [rad] (live)
  std::uint64_t seed = 0;                   // from this seed
  std::vector<int> robot_geoms;             // the robot's geoms (the rest is the world: obstacles, the person)
  std::vector<int> moving_mocap;            // the moving obstacles' mocap bodies,
  Matrix3x moving_center, moving_velocity;  // their centres at t = 0 [m] and velocities [m/s]
  std::vector<int> part_mocap;              // the person's parts' mocap bodies, in the parts' order
  std::vector<int> obstacle_mocap;          // every obstacle's mocap body, for place_obstacles (live)
};

class MujocoPlant : public Plant {
 public:
  // Steps a copy of ``data`` of ``model`` (both the caller's, untouched), the arm at rest at
  // ``q0`` and the world placed at t = 0. Raises InvalidInput for settings that do not fit.
  MujocoPlant(const mjModel* model, const mjData* data, MujocoPlantSettings settings, const Vector& q0);
  ~MujocoPlant() override;
  MujocoPlant(const MujocoPlant&) = delete;
  MujocoPlant& operator=(const MujocoPlant&) = delete;

  const Vector& read() override;
  const Vector& controller_joints(const Vector& reading) override;
  const Vector& q_command() const override { return q_command_; }
  const Vector& q() override;
  int parts() const override { return static_cast<int>(settings_.part_mocap.size()); }
  void place_obstacles(const Obstacles& obstacles) override;
  Contact advance(const Vector& qd, const Human* start, const Human* end) override;

 private:
  void place_world(double t, const Human* start, const Human* end, double fraction);
  Contact largest_contact() const;
  void check() const;

  mjModel* model_ = nullptr;
  mjData* data_ = nullptr;
  MujocoPlantSettings settings_;
  int n_;
  double timestep_, time_ = 0.0;
  int reads_ = 0;
  std::vector<char> is_robot_;  // per geom
  Matrix in_flight_;            // (n, latency_steps + 1): a ring of the commands on their way
  int oldest_ = 0, in_line_ = 0;
  Vector applied_, q_command_, target_, estimate_, estimated_target_, reading_, joints_, q_;
  std::mt19937_64 random_;
  std::normal_distribution<double> normal_;
};

}  // namespace cobot
