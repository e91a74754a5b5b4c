#include "geometry.hpp"

#include <coal/collision_data.h>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>

namespace cobot {

void Obstacles::reserve(int capacity) {
  if (static_cast<int>(shape.size()) >= capacity) return;  // grows only: no allocation once the count is known
  shape.resize(capacity);
  rotation.resize(capacity);
  for (Matrix3x* m : {&a, &b, &center, &size, &velocity, &sweep}) m->conservativeResize(3, capacity);
  radius.conservativeResize(capacity);
}

void Obstacles::assign(const Eigen::Ref<const Matrix>& rows) {
  const ObstacleRow& f = obstacle_row();
  require(rows.cols() == f.layout.size(), "obstacles must have obstacle_row().layout.size() columns");
  reserve(static_cast<int>(rows.rows()));
  count = static_cast<int>(rows.rows());
  for (int i = 0; i < count; ++i) {
    const auto row = rows.row(i);
    const double kind = row[f.shape];
    require(kind == 0.0 || kind == 1.0 || kind == 2.0, "obstacle shape must be 0 (sphere), 1 (capsule) or 2 (box)");
    shape[i] = static_cast<Shape>(static_cast<int>(kind));
    a.col(i) = row.segment<3>(f.a).transpose();
    b.col(i) = row.segment<3>(f.b).transpose();
    radius[i] = row[f.radius];
    center.col(i) = row.segment<3>(f.center).transpose();
    size.col(i) = row.segment<3>(f.size).transpose();
    for (int r = 0; r < 3; ++r) rotation[i].row(r) = row.segment<3>(f.rotation + 3 * r);
    velocity.col(i) = row.segment<3>(f.velocity).transpose();
    sweep.col(i) = row.segment<3>(f.sweep).transpose();
  }
}

void Obstacles::assign(const Obstacles& other) {
  reserve(other.count);
  count = other.count;
  std::copy_n(other.shape.begin(), count, shape.begin());
  std::copy_n(other.rotation.begin(), count, rotation.begin());
  for (auto [to, from] : {std::pair{&a, &other.a},
                          {&b, &other.b},
                          {&center, &other.center},
                          {&size, &other.size},
                          {&velocity, &other.velocity},
                          {&sweep, &other.sweep}})
    to->leftCols(count) = from->leftCols(count);
  radius.head(count) = other.radius.head(count);
}

void Obstacles::add_capsule(const Vector3& a_, const Vector3& b_, double radius_, const Vector3& velocity_,
                            const Vector3& sweep_) {
  reserve(count + 1);
  const int i = count++;
  shape[i] = Shape::capsule;
  a.col(i) = a_;
  b.col(i) = b_;
  radius[i] = radius_;
  center.col(i) = (a_ + b_) / 2;
  size.col(i).setZero();
  rotation[i].setIdentity();
  velocity.col(i) = velocity_;
  sweep.col(i) = sweep_;
}

void Pairs::reserve(int capacity) {
  if (body.size() >= capacity) return;
  body.resize(capacity);
  obstacle.resize(capacity);
  distance.resize(capacity);
  p_robot.resize(3, capacity);
  p_obstacle.resize(3, capacity);
  normal.resize(3, capacity);
}

namespace {

// One pair from the closest points c1 on the body's axis and c2 on the obstacle's axis
// (solver/geometry.py's _surface_points); offset = c2 − c1.
void add_surface_points(const Matrix3x& a, const Matrix3x& b, const Vector& radius, int body, int obstacle,
                        double obstacle_radius, const Vector3& c1, const Vector3& c2, double d, Vector3 offset,
                        Pairs& pairs) {
  double centre_distance = d + radius[body] + obstacle_radius;
  if (centre_distance <= 1e-9) {  // the axes cross: any direction away from the body's axis will do
    offset = c2 - (a.col(body) + b.col(body)) / 2;
    centre_distance = std::sqrt(offset.dot(offset));
    if (centre_distance <= 1e-9) {
      offset = Vector3(0.0, 0.0, 1.0);
      centre_distance = 1.0;
    }
  }
  const Vector3 n = offset / centre_distance;
  const int k = pairs.count++;
  pairs.body[k] = body;
  pairs.obstacle[k] = obstacle;
  pairs.distance[k] = d;
  pairs.p_robot.col(k) = c1 + radius[body] * n;
  pairs.p_obstacle.col(k) = c2 - obstacle_radius * n;
  pairs.normal.col(k) = n;
}

double clamp01(double x) { return np_min(np_max(x, 0.0), 1.0); }

// The closest point of each body's axis to each sphere's centre.
void sphere_pairs(const Matrix3x& a, const Matrix3x& b, const Vector& radius, const Obstacles& obstacles,
                  double max_distance, Pairs& pairs) {
  for (int body = 0; body < a.cols(); ++body) {
    const Vector3 start = a.col(body), axis = b.col(body) - a.col(body);
    const double length2 = np_max(axis.dot(axis), 1e-12);
    for (int o = 0; o < obstacles.count; ++o) {
      if (obstacles.shape[o] != Shape::sphere) continue;
      const Vector3 to_centre = obstacles.a.col(o) - start;
      const double s = clamp01(to_centre.dot(axis) / length2);
      const Vector3 offset = to_centre - s * axis;
      const double d = std::sqrt(offset.dot(offset)) - radius[body] - obstacles.radius[o];
      if (d <= max_distance)
        add_surface_points(a, b, radius, body, o, obstacles.radius[o], start + s * axis, obstacles.a.col(o), d, offset,
                           pairs);
    }
  }
}

// The closest points c1 on a1–b1 and c2 on a2–b2: Ericson's clamped solution as three clamped
// projections (solver/geometry.py's closest_points_segments).
void closest_points_segments(const Vector3& a1, const Vector3& b1, const Vector3& a2, const Vector3& b2, Vector3& c1,
                             Vector3& c2) {
  constexpr double tiny = 1e-12;
  const Vector3 d1 = b1 - a1, d2 = b2 - a2, r = a1 - a2;
  const double aa = d1.dot(d1), bb = d1.dot(d2), cc = d1.dot(r), ee = d2.dot(d2), ff = d2.dot(r);
  double s = clamp01((bb * ff - cc * ee) / np_max(aa * ee - bb * bb, tiny));
  const double t = clamp01((bb * s + ff) / np_max(ee, tiny));
  s = clamp01((bb * t - cc) / np_max(aa, tiny));
  c1 = a1 + s * (b1 - a1);
  c2 = a2 + t * (b2 - a2);
}

// Every (capsule, capsule obstacle) pair: the closest points of two segments, or of a segment
// and a parallelogram for a swept capsule. A pair whose bounding spheres are farther apart than
// max_distance (by more than rounding) is skipped: its distance would be too.
void capsule_obstacle_pairs(const Matrix3x& a, const Matrix3x& b, const Vector& radius, const Obstacles& obstacles,
                            double max_distance, Pairs& pairs) {
  for (int body = 0; body < a.cols(); ++body) {
    const Vector3 a1 = a.col(body), b1 = b.col(body), middle = (a1 + b1) / 2;
    const double reach = (b1 - a1).norm() / 2 + radius[body] + max_distance + 1e-9;
    for (int o = 0; o < obstacles.count; ++o) {
      if (obstacles.shape[o] != Shape::capsule) continue;
      const Vector3 axis = obstacles.b.col(o) - obstacles.a.col(o), sweep = obstacles.sweep.col(o);
      const Vector3 centre = obstacles.a.col(o) + (axis + sweep) / 2;  // of the swept shape
      if ((centre - middle).norm() > reach + (axis.norm() + sweep.norm()) / 2 + obstacles.radius[o]) continue;
      Vector3 c1, c2;
      if ((obstacles.sweep.col(o).array() != 0.0).any())
        closest_points_swept(a1, b1, obstacles.a.col(o), obstacles.b.col(o), obstacles.sweep.col(o), c1, c2);
      else
        closest_points_segments(a1, b1, obstacles.a.col(o), obstacles.b.col(o), c1, c2);
      const Vector3 offset = c2 - c1;
      const double d = std::sqrt(offset.dot(offset)) - radius[body] - obstacles.radius[o];
      if (d <= max_distance) add_surface_points(a, b, radius, body, o, obstacles.radius[o], c1, c2, d, offset, pairs);
    }
  }
}

// Capsule-to-box pairs through coal, after a bounding-sphere cull.
void box_pairs(const Matrix3x& a, const Matrix3x& b, const Vector& radius, const Obstacles& obstacles,
               double max_distance, Pairs& pairs) {
  const coal::DistanceRequest request;
  for (int o = 0; o < obstacles.count; ++o) {
    if (obstacles.shape[o] != Shape::box) continue;
    const Vector3 center = obstacles.center.col(o), size = obstacles.size.col(o);
    const double bounding_radius = std::sqrt(size.dot(size)) / 2;
    const coal::Box box(size.x(), size.y(), size.z());
    const coal::Transform3s box_placement(obstacles.rotation[o], center);
    for (int body = 0; body < a.cols(); ++body) {
      const Vector3 axis = b.col(body) - a.col(body), mid = (a.col(body) + b.col(body)) / 2;
      const double length = std::sqrt(axis.dot(axis));
      const double reach = length / 2 + radius[body] + bounding_radius + max_distance;
      if (!((mid - center).norm() <= reach)) continue;
      const coal::Capsule capsule(radius[body], length);
      const Matrix3 rotation =
          length > 1e-9 ? Eigen::Quaterniond::FromTwoVectors(Vector3::UnitZ(), axis / length).toRotationMatrix()
                        : Matrix3::Identity();
      coal::DistanceResult result;
      const double d = coal::distance(&capsule, coal::Transform3s(rotation, mid), &box, box_placement, request, result);
      if (d > max_distance) continue;
      const Vector3 p1 = result.nearest_points[0], p2 = result.nearest_points[1];
      Vector3 n = d <= 1e-9 ? Vector3(result.normal) : Vector3((p2 - p1) / d);
      n /= n.norm();
      const int k = pairs.count++;
      pairs.body[k] = body;
      pairs.obstacle[k] = o;
      pairs.distance[k] = d;
      pairs.p_robot.col(k) = p1;
      pairs.p_obstacle.col(k) = p2;
      pairs.normal.col(k) = n;
    }
  }
}

}  // namespace

void closest_points_swept(const Vector3& a1, const Vector3& b1, const Vector3& a2, const Vector3& b2, const Vector3& w,
                          Vector3& c1, Vector3& c2) {
  // The squared distance is a convex quadratic in (s, u, τ) on the unit cube: 0 where the
  // segment crosses the parallelogram, otherwise least on a face of the cube. Candidates: the
  // four edges (segment–segment), each end's projection where it falls inside, the crossing.
  constexpr double inf = std::numeric_limits<double>::infinity();
  std::array<Vector3, 7> p1, p2;
  const Vector3 d = b2 - a2, far = Vector3::Constant(inf);
  closest_points_segments(a1, b1, a2, b2, p1[0], p2[0]);
  closest_points_segments(a1, b1, a2 + w, b2 + w, p1[1], p2[1]);
  closest_points_segments(a1, b1, a2, a2 + w, p1[2], p2[2]);
  closest_points_segments(a1, b1, b2, b2 + w, p1[3], p2[3]);
  const Vector3 normal = d.cross(w);
  const double dd = d.dot(d), dw = d.dot(w), ww = w.dot(w);
  const double area = normal.dot(normal);    // = dd·ww − dw², the Gram determinant
  const bool face = area > 1e-12 * dd * ww;  // a parallelogram, not a segment
  const double det = face ? area : 1.0;
  // Whether p's projection onto the plane falls inside the parallelogram; the projection.
  const auto inside = [&](const Vector3& p, Vector3& projection) {
    const Vector3 r = p - a2;
    const double rd = r.dot(d), rw = r.dot(w);
    const double u = (rd * ww - rw * dw) / det, tau = (rw * dd - rd * dw) / det;
    projection = a2 + u * d + tau * w;
    return face && u >= 0 && u <= 1 && tau >= 0 && tau <= 1;
  };
  Vector3 projection;
  p1[4] = a1;
  p2[4] = inside(a1, projection) ? projection : far;
  p1[5] = b1;
  p2[5] = inside(b1, projection) ? projection : far;
  const Vector3 e = b1 - a1;
  const double along = e.dot(normal);
  const bool crossing = face && std::abs(along) > 1e-12 * std::sqrt(area * e.dot(e));
  const double s = (a2 - a1).dot(normal) / (crossing ? along : 1.0);
  const Vector3 x = a1 + s * e;
  const bool hit = inside(x, projection) && crossing && s >= 0 && s <= 1;
  p1[6] = x;
  p2[6] = hit ? x : far;
  // np.argmin of the distances, NaN counted as +∞: the first of the nearest.
  int best = 0;
  double nearest = inf;
  for (int k = 0; k < 7; ++k) {
    const Vector3 offset = p2[k] - p1[k];
    const double distance = std::sqrt(offset.dot(offset));
    if (distance < nearest) {
      best = k;
      nearest = distance;
    }
  }
  c1 = p1[best];
  c2 = p2[best];
}

void capsule_pairs(const Matrix3x& a, const Matrix3x& b, const Vector& radius, const Obstacles& obstacles,
                   double max_distance, Pairs& pairs) {
  pairs.reserve(static_cast<int>(a.cols()) * obstacles.count);
  pairs.count = 0;
  sphere_pairs(a, b, radius, obstacles, max_distance, pairs);
  capsule_obstacle_pairs(a, b, radius, obstacles, max_distance, pairs);
  box_pairs(a, b, radius, obstacles, max_distance, pairs);
}

namespace {

// The view cone's point closest to ``p``: apex ``eye``, unit axis ``u``, half-angle ``theta``
// [rad]. With x = (p − eye)·u and ρ the distance to the axis: inside d = 0; where the apex is
// closest d = ‖p − eye‖; elsewhere d = ρ cos θ − x sin θ, with the surface's unit normal as
// gradient (docs/method.md §8).
GazePoint closest_cone_point(const Vector3& p, const Vector3& eye, const Vector3& u, double theta) {
  const Vector3 w = p - eye;
  const double along = w.dot(u);
  const Vector3 radial = w - along * u;
  const double rho = std::sqrt(radial.dot(radial)), cos = std::cos(theta), sin = std::sin(theta);
  if (along >= 0 && rho * cos <= along * sin) return {p, 0.0, Vector3::Zero()};
  if (along * cos + rho * sin <= 0) {
    const double distance = std::sqrt(w.dot(w));
    return {eye, distance, w / distance};
  }
  const Vector3 row = cos * radial / rho - sin * u;
  const double distance = rho * cos - along * sin;
  return {p - distance * row, distance, row};
}

}  // namespace

GazePoint closest_gaze_point(const Vector3& p_ee, const Vector3& eye, const Vector3& gaze, GazeModel model,
                             double half_angle) {
  const Vector3 u = gaze / std::sqrt(gaze.dot(gaze));
  if (model == GazeModel::cone) return closest_cone_point(p_ee, eye, u, half_angle * (EIGEN_PI / 180.0));
  const double along = (p_ee - eye).dot(u);
  const bool behind = model == GazeModel::ray && along < 0;
  const Vector3 point = behind ? eye : Vector3(eye + along * u);
  const Vector3 offset = p_ee - point;
  const double distance = std::sqrt(offset.dot(offset));
  if (distance < 1e-12) return {point, 0.0, Vector3::Zero()};
  const Vector3 n_h = offset / distance;
  return {point, distance, behind ? n_h : Vector3(n_h - n_h.dot(u) * u)};
}

}  // namespace cobot
