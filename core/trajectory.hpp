// The offline trajectory (docs/method.md §1), as solver/trajectory.py: straight segments from a
// start pose to a goal pose, the position along the line and the orientation by slerp, both with
// s(τ) = 3τ² − 2τ³, τ = clamp(t / T_f, 0, 1).
//
// The core builds no trajectory from a scenario: Python does (solver/trajectory.py's
// trajectory_from_spec) and hands over each segment's start, goal and duration.
#pragma once

#include <vector>

#include "common.hpp"

namespace cobot {

struct Pose {
  Matrix3 rotation = Matrix3::Identity();
  Vector3 translation = Vector3::Zero();
};

// s(τ) = 3τ² − 2τ³ on τ clamped to [0, 1] (NaN stays NaN, as Python's min and max leave it).
double time_law(double tau);

// A straight move from ``start`` to ``goal`` in ``duration`` seconds.
class Segment {
 public:
  // Raises InvalidInput when a pose is not finite or the duration is not positive and finite.
  Segment(const Pose& start, const Pose& goal, double duration);

  const Pose& start() const { return start_; }
  const Pose& goal() const { return goal_; }
  double duration() const { return duration_; }
  // The reference pose at ``t`` [s] from the segment's start, into ``pose``.
  void sample(double t, Pose& pose) const;

 private:
  Pose start_, goal_;
  Eigen::Quaterniond start_rotation_, goal_rotation_;  // as pin.Quaternion(R) makes them
  double duration_;
};

// A chain of segments, each starting where the previous one ends.
class Trajectory {
 public:
  // Raises InvalidInput without a segment.
  explicit Trajectory(std::vector<Segment> segments);

  const std::vector<Segment>& segments() const { return segments_; }
  // T_f: the sum of the segment durations [s].
  double duration() const { return ends_.back(); }
  const Pose& goal() const { return segments_.back().goal(); }
  // The reference pose r(t) into ``pose``; before 0 the start, after T_f the goal. Allocates nothing.
  void sample(double t, Pose& pose) const;
  Pose sample(double t) const;
  // The same path travelled back, for looping forward then back.
  Trajectory reversed() const;

 private:
  std::vector<Segment> segments_;
  std::vector<double> ends_;  // each segment's end time, np.cumsum of the durations
};

}  // namespace cobot
