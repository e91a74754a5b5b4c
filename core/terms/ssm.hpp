// Speed and separation monitoring (ISO/TS 15066): keep the robot far enough from the person to
// stop in time (docs/method.md §10), as solver/terms/ssm.py.
//
// Every period, for every pair of a robot capsule and a part of the person's body (where the
// person is now), with d the pair's distance, n its unit normal from the robot to the person and
// v_h the person's speed toward the robot, the robot's speed toward the person nᵀ J_p qd may not
// exceed v_max(d), the speed at which the protective separation distance S_p equals d. The task
// (ṙ and the trajectory's clock) is slowed so that it asks for at most a fraction of v_max by
// itself, and stopped where even v_r = 0 leaves no margin.
#pragma once

#include "../least_squares.hpp"
#include "term.hpp"

namespace cobot {

struct SpeedSeparationParameters {
  bool enabled = false;
  double human_speed = 1.6;    // v_h when the person's velocity is not measured [m/s]
  double reaction_time = 0.1;  // T_r; also the person's prediction horizon (docs/method.md §9) [s]
  double deceleration = 2.0;   // a: the robot's braking at a point [m/s²]
  double intrusion = 0.0;      // C [m]
  double uncertainty = 0.05;   // Z [m]
};

// v_max(d) ≥ 0: the robot speed toward the person at which S_p = d, 0 where even v_r = 0 gives
// S_p ≥ d (docs/method.md §10).
// ``estimated`` is the estimate's position uncertainty, added to Z [m] (docs/method.md §10.2).
double allowed_speed(double distance, double human_speed, const SpeedSeparationParameters& values,
                     double estimated = 0.0);

// S_p = v_h·(T_r + v_r/a) + v_r·T_r + v_r²/(2a) + C + Z [m], with v_r clipped at 0 (moving away
// counts as still) (docs/method.md §10).
double protective_distance(double v_r, double v_h, const SpeedSeparationParameters& values, double estimated = 0.0);

// The robot and the person at one configuration (solver/terms/ssm.py's Separation): every
// (robot capsule, body part) pair, ``pairs.obstacle`` indexing the person's parts.
struct Separation {
  Pairs pairs;
  Vector human_speed;      // (P,) v_h per pair [m/s]
  Vector allowed;          // (P,) v_max(d) per pair [m/s]
  Matrix rows;             // (P, n) nᵀ J_p(q, p_robot) per pair
  int closest = 0;         // the pair with the smallest distance
  double estimated = 0.0;  // the person's position uncertainty added to Z [m]

  // min over pairs of d − S_p(v_r = 0) [m]: ≤ 0 while the person is inside the keep-out
  // distance (docs/method.md §10.1).
  double clearance(const SpeedSeparationParameters& values) const;
};

// S ≥ S_p(v_r) between the robot and the person, by the task's time scale and one row per close pair.
class SpeedSeparation : public Term {
 public:
  static constexpr double kHeadroom = 0.9;    // the task's own approach speed stays within this fraction of v_max
  static constexpr double kSpeedFloor = 0.1;  // [m/s] the scale divides by no approach speed below this
  static constexpr double kResumeTime = 0.5;  // [s] the scale rises from 0 to 1 in no less than this

  explicit SpeedSeparation(const Robot& robot);

  SpeedSeparationParameters values;

  // This period's separation, or null when monitoring is off, there is no person, or the
  // kinematics are not finite (a joint without a reading: the period brakes).
  const Separation* monitor(const KinematicState& state, const Robot& robot, const Period& period);
  // The robot at ``state`` against the person where they are now, whether monitoring is on or
  // not (solver/terms/ssm.py's separation); valid until the next call or period.
  const Separation& separation(const KinematicState& state, const Robot& robot, const Human& human);
  // Only the (robot capsule, body part) pairs of ``separation``, without speeds or rows (the
  // protective stop's clearance without monitoring); valid until the next call or period.
  const Pairs& pairs(const KinematicState& state, const Robot& robot, const Human& human);
  // The factor s ∈ [0, 1] on the task and the trajectory's clock, from ``previous``, the last
  // period's s (docs/method.md §10).
  double time_scale(const Separation& watch, const KinematicState& state, const Period& period, double previous);

  Rows prepare(TermContext& context, const Period& period) override;
  bool block(TermContext& context, const Period& period, QpBlock& block) override;

 private:
  Separation separation_;
  Obstacles parts_;       // the person's parts, still
  Eigen::VectorXi keep_;  // the pairs whose v_max the robot could exceed within the period's box
  int kept_ = 0;
  Vector r_dot_, held_, task_, speeds_;
  LeastSquares least_squares_;
};

}  // namespace cobot
