// Obstacles, closest points between them and the robot's capsules, and the gaze
// (docs/method.md §4, §7), as solver/geometry.py computes them.
#pragma once

#include <vector>

#include "common.hpp"
#include "layout.hpp"

namespace cobot {

enum class Shape { sphere = 0, capsule = 1, box = 2 };

// The obstacles of one period, one column each (solver/geometry.py's Obstacle); capacity only grows.
struct Obstacles {
  int count = 0;
  std::vector<Shape> shape;
  // A capsule's sweep w: the capsule is the union of its translates by τ·w, τ ∈ [0, 1]
  // (docs/method.md §9); zero for a still one.
  Matrix3x a, b, center, size, velocity, sweep;
  Vector radius;
  std::vector<Matrix3> rotation;

  // Copies ``rows``, one obstacle_row() each; raises InvalidInput for an unknown shape.
  void assign(const Eigen::Ref<const Matrix>& rows);
  // Copies ``other``'s obstacles.
  void assign(const Obstacles& other);
  // Appends the capsule a–b of ``radius``, moving at ``velocity`` [m/s] and swept along ``sweep`` [m].
  void add_capsule(const Vector3& a, const Vector3& b, double radius, const Vector3& velocity, const Vector3& sweep);

 private:
  // Room for ``capacity`` obstacles, the first ``count`` kept.
  void reserve(int capacity);
};

// The (body, obstacle) pairs within the influence distance, in solver/geometry.py's order:
// spheres, then capsules, each body by body; then boxes, each box by box.
struct Pairs {
  int count = 0;
  Eigen::VectorXi body, obstacle;
  Vector distance;                       // surface distance d [m]
  Matrix3x p_robot, p_obstacle, normal;  // closest points, and n from the robot to the obstacle

  void reserve(int capacity);
};

// Every pair closer than ``max_distance`` [m] between the capsules (ends a, b in the world, radii)
// and the obstacles.
void capsule_pairs(const Matrix3x& a, const Matrix3x& b, const Vector& radius, const Obstacles& obstacles,
                   double max_distance, Pairs& pairs);

// The closest points c1 on segment a1–b1 and c2 on the parallelogram swept by segment a2–b2
// along w, {a2 + u (b2 − a2) + τ w : u, τ ∈ [0, 1]}: the nearest of seven closed forms
// (docs/method.md §9, solver/geometry.py's closest_points_swept).
void closest_points_swept(const Vector3& a1, const Vector3& b1, const Vector3& a2, const Vector3& b2, const Vector3& w,
                          Vector3& c1, Vector3& c2);

enum class GazeModel { ray, line, cone };

// The gaze point closest to the end effector (docs/method.md §7, §8).
struct GazePoint {
  Vector3 point;    // G* [m]
  double distance;  // d_h [m]
  Vector3 row;      // ∇d_hᵀ = row · J_p
};

// The point of the gaze ray, line or view cone (half-angle ``half_angle`` [degrees]) closest to ``p_ee``.
GazePoint closest_gaze_point(const Vector3& p_ee, const Vector3& eye, const Vector3& gaze, GazeModel model,
                             double half_angle);

}  // namespace cobot
