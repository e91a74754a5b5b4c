// Types and numeric rules shared by the compiled core.
//
// Every function that mirrors a numpy expression of solver/ keeps numpy's NaN rules, so that
// a state without a reading (NaN) takes the same path through the period as in Python
// (docs/method.md §12): np.maximum/np.minimum propagate NaN, Python's max/min do not.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace cobot {

using Vector = Eigen::VectorXd;
using Vector3 = Eigen::Vector3d;
using Matrix3 = Eigen::Matrix3d;
using Matrix3x = Eigen::Matrix<double, 3, Eigen::Dynamic>;
using Matrix6xd = Eigen::Matrix<double, 6, Eigen::Dynamic>;
// numpy's layout, and the one ProxQP's dense solver takes without a copy.
using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ColumnMatrix = Eigen::MatrixXd;

inline constexpr double kInfinity = 1e20;  // what ProxQP takes as an absent bound (docs/method.md §2)
inline const double kNaN = std::numeric_limits<double>::quiet_NaN();

// What the caller got wrong (a size, a non-finite parameter, an unknown name): ValueError in Python.
class InvalidInput : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// A literal ``message`` allocates nothing unless the check fails: the form for the period.
inline void require(bool condition, const char* message) {
  if (!condition) throw InvalidInput(message);
}
// For checks outside the period (construction, configuration), with a composed message.
inline void require(bool condition, const std::string& message) {
  if (!condition) throw InvalidInput(message);
}

// np.maximum and np.minimum: NaN in either argument gives NaN.
inline double np_max(double a, double b) { return (std::isnan(a) || std::isnan(b)) ? kNaN : (b > a ? b : a); }
inline double np_min(double a, double b) { return (std::isnan(a) || std::isnan(b)) ? kNaN : (b < a ? b : a); }
// np.clip(x, low, high) = np.minimum(np.maximum(x, low), high).
inline double np_clip(double x, double low, double high) { return np_min(np_max(x, low), high); }

// Python's max(a, b) and min(a, b): the first argument unless the second compares larger (smaller).
inline double py_max(double a, double b) { return b > a ? b : a; }
inline double py_min(double a, double b) { return b < a ? b : a; }

// σ(x) = 10x³ − 15x⁴ + 6x⁵ on x clamped to [0, 1] (docs/method.md §5).
inline double quintic(double x) {
  x = py_min(py_max(x, 0.0), 1.0);
  return std::pow(x, 3) * (10 - 15 * x + 6 * std::pow(x, 2));
}

}  // namespace cobot
