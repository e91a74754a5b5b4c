// The robot model and one period's kinematics (docs/method.md §1, §4, §6), as solver/robot.py
// and solver/kinematics.py compute them.
//
// Only kinematics.cpp includes Pinocchio: the rest of the core sees Eigen arrays.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common.hpp"

namespace cobot {

// What solver/robot.py's RobotModel knows, handed over as plain data: the URDF, the
// controlled joints and end-effector frames, the collision capsules (in their joints' frames)
// and the limits.
struct RobotDescription {
  std::string urdf_path;
  std::vector<std::string> joints;
  std::vector<std::string> ee_frames;
  Eigen::VectorXi capsule_joints;  // (B,) Pinocchio joint index of each capsule
  Matrix3x capsule_a, capsule_b;   // (3, B) segment ends in the joint's frame [m]
  Vector capsule_radii;            // (B,) [m]
  Vector q_min, q_max, v_max, a_max;
  double m_max = 0.0;
};

class Kinematics;

// The reduced Pinocchio model; immutable once built, shared by every controller of the robot.
class Robot {
 public:
  // Raises InvalidInput for an unreadable URDF, an unknown joint or frame, or inconsistent data.
  explicit Robot(const RobotDescription& description);
  ~Robot();
  Robot(const Robot&) = delete;
  Robot& operator=(const Robot&) = delete;

  int nv() const { return nv_; }
  int tasks() const { return static_cast<int>(description_.ee_frames.size()); }
  int bodies() const { return static_cast<int>(description_.capsule_radii.size()); }
  const RobotDescription& description() const { return description_; }
  // supports(j, i) = 1 when velocity i moves joint j's body.
  const ColumnMatrix& supports() const { return supports_; }

 private:
  friend class Kinematics;
  struct Model;
  std::unique_ptr<Model> model_;
  RobotDescription description_;
  ColumnMatrix supports_;
  int nv_ = 0;
};

// The kinematics at one configuration (solver/kinematics.py's KinematicState).
struct KinematicState {
  Vector q;
  Matrix3x ee_position;           // (3, E) every end effector, in the order of the robot's frames
  Matrix3x ee_rotation;           // (3, 3E)
  ColumnMatrix J;                 // (6E, n) their LOCAL_WORLD_ALIGNED Jacobians, stacked
  ColumnMatrix J_world;           // (6, n) spatial axes at the world origin, for point Jacobians
  Matrix3x capsule_a, capsule_b;  // (3, B) capsule ends in the world [m]
  double m = 0.0;                 // manipulability of the first end effector (docs/method.md §6)
  ColumnMatrix Y;                 // (6, n) (J Jᵀ)⁻¹ J of the first end effector, when m is defined
  bool gram_ok = false;           // whether J Jᵀ had a Cholesky factor

  // The first end effector's rows.
  auto J_first() const { return J.topRows<6>(); }
};

// One controller's Pinocchio data and the buffers of its kinematics.
class Kinematics {
 public:
  explicit Kinematics(std::shared_ptr<const Robot> robot);
  ~Kinematics();
  Kinematics(const Kinematics&) = delete;
  Kinematics& operator=(const Kinematics&) = delete;

  const Robot& robot() const { return *robot_; }
  // Every field of ``state`` at ``q`` (size already checked).
  void compute(const Vector& q, KinematicState& state);
  // Exact ∇m at the state's configuration from its J alone: ∂m/∂q_i = m · trace(J⁺ ∂J/∂q_i)
  // (docs/method.md §6); zero where m < 1e-12.
  void manipulability_gradient(const KinematicState& state, Vector& gradient);
  // ∇m by central differences of m = sqrt(det(J Jᵀ)), as the original work (docs/method.md §6).
  void numeric_manipulability_gradient(const Vector& q, Vector& gradient);
  // H_m = ∇²m, symmetric: central differences of the exact gradient (``analytic``) or the
  // original work's second differences of m (``numeric``).
  void manipulability_hessian(const Vector& q, bool analytic, ColumnMatrix& hessian);

 private:
  struct Data;
  double manipulability_at(const Vector& q);
  void gradient_at(const Vector& q, Vector& gradient);
  std::shared_ptr<const Robot> robot_;
  std::unique_ptr<Data> data_;
};

// The rotation vector of R (SO(3) log), Pinocchio's log3.
Vector3 log3(const Matrix3& R);

}  // namespace cobot
