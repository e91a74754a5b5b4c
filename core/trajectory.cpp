#include "trajectory.hpp"

#include <algorithm>

namespace cobot {

double time_law(double tau) {
  tau = py_min(py_max(tau, 0.0), 1.0);
  return 3 * std::pow(tau, 2) - 2 * std::pow(tau, 3);
}

Segment::Segment(const Pose& start, const Pose& goal, double duration)
    : start_(start), goal_(goal), start_rotation_(start.rotation), goal_rotation_(goal.rotation), duration_(duration) {
  for (const Pose* pose : {&start, &goal})
    require(pose->rotation.allFinite() && pose->translation.allFinite(), "a segment's poses must be finite");
  require(std::isfinite(duration) && duration > 0, "a segment's duration must be a positive number");
}

void Segment::sample(double t, Pose& pose) const {
  const double s = time_law(t / duration_);
  pose.translation = start_.translation + s * (goal_.translation - start_.translation);
  pose.rotation = start_rotation_.slerp(s, goal_rotation_).toRotationMatrix();
}

Trajectory::Trajectory(std::vector<Segment> segments) : segments_(std::move(segments)) {
  require(!segments_.empty(), "a trajectory needs at least one segment");
  double end = 0.0;
  for (const Segment& segment : segments_) ends_.push_back(end += segment.duration());
}

void Trajectory::sample(double t, Pose& pose) const {
  // np.searchsorted(ends, t, side="right"), capped at the last segment
  const auto index =
      std::min<size_t>(std::upper_bound(ends_.begin(), ends_.end(), t) - ends_.begin(), segments_.size() - 1);
  const double begin = ends_[index] - segments_[index].duration();
  segments_[index].sample(t - begin, pose);
}

Pose Trajectory::sample(double t) const {
  Pose pose;
  sample(t, pose);
  return pose;
}

Trajectory Trajectory::reversed() const {
  std::vector<Segment> back;
  for (auto segment = segments_.rbegin(); segment != segments_.rend(); ++segment)
    back.emplace_back(segment->goal(), segment->start(), segment->duration());
  return Trajectory(std::move(back));
}

}  // namespace cobot
