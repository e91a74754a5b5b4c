// The interface every term of docs/method.md implements, as solver/terms/base.py's Term:
// a term reserves its slack columns, says how many rows it adds, and fills its block of
// H, g, A, b, C, u and the bounds from the state.
#pragma once

#include "../geometry.hpp"
#include "../kinematics.hpp"
#include "../qp.hpp"

namespace cobot {

// The person: eyes, gaze, body and velocity (docs/method.md §7, §9, §10; solver/terms/base.py's Human).
struct Human {
  static constexpr int kMaxParts = 9;  // the body's parts (solver/person.py's PARTS)

  Vector3 eye = Vector3::Zero();    // G1 [m]
  Vector3 gaze = Vector3::UnitX();  // G2 − G1
  // The figure the robot keeps clear of, where it is now (Human.figure().capsules()): each
  // part's segment ends and radius [m]; the head's two ends coincide.
  int parts = 0;
  Eigen::Matrix<double, 3, kMaxParts> part_a, part_b;
  Eigen::Matrix<double, kMaxParts, 1> part_radius;
  bool measured = false;  // whether the parts' velocities are measured
  // Each part's velocity, the mean of its joints' [m/s], and half the difference of their
  // speeds ½‖v_b − v_a‖ [m/s] (solver/person.py's Capsules), when measured.
  Eigen::Matrix<double, 3, kMaxParts> part_velocity = Eigen::Matrix<double, 3, kMaxParts>::Zero();
  Eigen::Matrix<double, kMaxParts, 1> part_spread = Eigen::Matrix<double, kMaxParts, 1>::Zero();
  double uncertainty = 0.0;  // the estimate's position uncertainty added to Z [m] (docs/method.md §10.2)

  // The parts from ``rows``, one part_row() each; raises InvalidInput for more than kMaxParts.
  void set_parts(const Eigen::Ref<const Matrix>& rows) {
    const PartRow& f = part_row();
    require(rows.cols() == f.layout.size() && rows.rows() <= kMaxParts,
            "parts must be (P, part_row().layout.size()), P ≤ 9");
    parts = static_cast<int>(rows.rows());
    for (int k = 0; k < parts; ++k) {
      part_a.col(k) = rows.row(k).segment<3>(f.a).transpose();
      part_b.col(k) = rows.row(k).segment<3>(f.b).transpose();
      part_radius[k] = rows(k, f.radius);
      part_velocity.col(k) = rows.row(k).segment<3>(f.velocity).transpose();
      part_spread[k] = rows(k, f.spread);
    }
  }

  // Every part moving at ``velocity`` [m/s] (a person translating as a whole), measured.
  void move_at(const Vector3& velocity) {
    measured = true;
    part_velocity.colwise() = velocity;
    part_spread.setZero();
  }
};

struct Separation;

// What a term needs to know about the current period besides the kinematics
// (solver/terms/base.py's Period); the arrays live in the controller's workspace.
struct Period {
  double t = 0.0;                                 // time since the start of the current trajectory [s]
  double dt = 0.01;                               // control period T [s]
  double duration = 0.0;                          // T_f [s]
  const Matrix3x* target_positions = nullptr;     // (3, E) r(t + T) of every end effector
  const Matrix3x* target_rotations = nullptr;     // (3, 3E)
  const Matrix3x* reference_positions = nullptr;  // r(t) of every end effector, or none when unknown
  const Matrix3x* reference_rotations = nullptr;
  const Obstacles* obstacles = nullptr;
  const Human* human = nullptr;  // none when null
  double q_weight = 1.0;
  bool force_relaxation = false;     // set by the fallback ladder
  bool secondary = true;             // false when the fallback ladder has dropped the secondary objectives
  double task_scale = 1.0;           // factor on ṙ
  const Vector* qd_lower = nullptr;  // the period's box on qd, set by the controller
  const Vector* qd_upper = nullptr;
  const Vector* qd_previous = nullptr;  // the previous period's command [rad/s]
  // The robot and the person for speed and separation monitoring (terms/ssm.hpp), set by the
  // controller; none while monitoring is off or there is no person.
  const Separation* separation = nullptr;

  int tasks() const { return static_cast<int>(target_positions->cols()); }
};

// What every term can read: the kinematics and the controller's derivatives of them.
struct TermContext {
  const KinematicState& state;
  Kinematics& kinematics;
};

class Term {
 public:
  virtual ~Term() = default;
  // Reserves the slack columns this term needs this period.
  virtual void reserve(const Period&, Layout&) const {}
  // The rows this term adds this period; computes what its block needs (solver/terms' block).
  virtual Rows prepare(TermContext&, const Period&) { return {}; }
  // Fills this term's block; false when the block cannot be formed (where Python raises an
  // error the controller catches), which fails the period's QP.
  virtual bool block(TermContext& context, const Period& period, QpBlock& block) = 0;
};

}  // namespace cobot
