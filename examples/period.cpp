// A robot's real-time controller on the compiled core, without Python: it builds the robot and
// its trajectory once, then every period reads the joints, steps the controller and sends the
// command. Here the robot is simulated by q += dt·qd, and everything comes from a plain text
// description (written by tests/test_core_example.py from a scenario):
//
//   urdf PATH
//   joints N NAME…            ee_frames E NAME…
//   capsules B  then B × (joint index, a (3), b (3), radius)
//   q_min N… q_max N… v_max N… a_max N…   m_max VALUE
//   segments S  then S × (start rotation (9, row by row), translation (3), goal likewise, duration)
//   obstacles K  then K rows of layout.hpp's ObstacleRow
//   dt VALUE  steps COUNT  q0 N…
//
// It prints each period's status, then the final configuration.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "follower.hpp"

namespace {

using namespace cobot;

class Reader {
 public:
  explicit Reader(const char* path) : in_(path) {
    if (!in_) throw std::runtime_error(std::string("cannot read ") + path);
  }
  // The next token, which must be ``key``.
  void expect(const std::string& key) {
    std::string token;
    if (!(in_ >> token) || token != key) throw std::runtime_error("expected '" + key + "', got '" + token + "'");
  }
  double number() {
    double value;
    if (!(in_ >> value)) throw std::runtime_error("expected a number");
    return value;
  }
  int count() { return static_cast<int>(number()); }
  std::string word() {
    std::string token;
    in_ >> token;
    return token;
  }
  Vector vector(int size) {
    Vector values(size);
    for (int k = 0; k < size; ++k) values[k] = number();
    return values;
  }
  Pose pose() {
    Pose pose;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) pose.rotation(r, c) = number();
    pose.translation = vector(3);
    return pose;
  }

 private:
  std::ifstream in_;
};

RobotDescription robot(Reader& in) {
  RobotDescription d;
  in.expect("urdf");
  d.urdf_path = in.word();
  in.expect("joints");
  for (int k = in.count(); k > 0; --k) d.joints.push_back(in.word());
  in.expect("ee_frames");
  for (int k = in.count(); k > 0; --k) d.ee_frames.push_back(in.word());
  in.expect("capsules");
  const int bodies = in.count();
  d.capsule_joints.resize(bodies);
  d.capsule_a.resize(3, bodies);
  d.capsule_b.resize(3, bodies);
  d.capsule_radii.resize(bodies);
  for (int b = 0; b < bodies; ++b) {
    d.capsule_joints[b] = in.count();
    d.capsule_a.col(b) = in.vector(3);
    d.capsule_b.col(b) = in.vector(3);
    d.capsule_radii[b] = in.number();
  }
  const int n = static_cast<int>(d.joints.size());
  for (auto [key, limit] :
       {std::pair{"q_min", &d.q_min}, {"q_max", &d.q_max}, {"v_max", &d.v_max}, {"a_max", &d.a_max}}) {
    in.expect(key);
    *limit = in.vector(n);
  }
  in.expect("m_max");
  d.m_max = in.number();
  return d;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: period_example DESCRIPTION\n";
    return 2;
  }
  try {
    Reader in(argv[1]);
    const auto model = std::make_shared<const Robot>(robot(in));
    in.expect("segments");
    std::vector<Segment> segments;
    for (int k = in.count(); k > 0; --k) {
      const Pose start = in.pose(), goal = in.pose();
      segments.emplace_back(start, goal, in.number());
    }
    const Follower follower({Trajectory(std::move(segments))});
    in.expect("obstacles");
    const int count = in.count(), width = obstacle_row().layout.size();
    Matrix rows(count, width);
    for (int k = 0; k < count; ++k) rows.row(k) = in.vector(width).transpose();
    Obstacles obstacles;
    obstacles.assign(rows);
    in.expect("dt");
    const double dt = in.number();
    in.expect("steps");
    const int steps = in.count();
    in.expect("q0");
    FollowerState state = FollowerState::at_rest(in.vector(model->nv()));

    Controller controller(model);  // every parameter at its default
    for (int k = 0; k < steps; ++k) {
      // A real controller reads the encoders into state.q here and sends workspace().qd after.
      const Status status = follower.step(controller, state, dt, obstacles, nullptr);
      std::printf("%s\n", status_name(status));
    }
    for (int j = 0; j < model->nv(); ++j) std::printf("%.17g%c", state.q[j], j + 1 < model->nv() ? ' ' : '\n');
  } catch (const std::exception& error) {
    std::cerr << "period_example: " << error.what() << "\n";
    return 1;
  }
  return 0;
}
