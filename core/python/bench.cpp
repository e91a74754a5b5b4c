#include <nanobind/stl/shared_ptr.h>

#include <algorithm>
#include <chrono>
#include <vector>

#include "../kinematics.hpp"
#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

namespace {

// The median of ``times`` [µs].
double median(std::vector<double> times) {
  std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
  return times[times.size() / 2];
}

}  // namespace

void bind_bench(nb::module_& m) {
  m.def(
      "gradient_times",
      [](std::shared_ptr<Robot> robot, MatrixIn configurations, int calls) {
        require(configurations.cols() == robot->nv(), "configurations must be (K, nv)");
        require(configurations.rows() > 0 && calls > 0, "configurations and calls must not be empty");
        using Clock = std::chrono::steady_clock;
        const auto us = [](Clock::duration d) { return std::chrono::duration<double, std::micro>(d).count(); };
        Kinematics kinematics(robot);
        Workspace workspace(*robot);  // sizes the state as a controller's
        KinematicState& state = workspace.state;
        Vector gradient(robot->nv());
        std::vector<double> exact, numeric;
        for (Eigen::Index k = 0; k < configurations.rows(); ++k) {
          const Vector q = configurations.row(k).transpose();
          kinematics.compute(q, state);
          const auto start = Clock::now();
          for (int i = 0; i < calls; ++i) kinematics.manipulability_gradient(state, gradient);
          const auto middle = Clock::now();
          for (int i = 0; i < calls; ++i) kinematics.numeric_manipulability_gradient(q, gradient);
          exact.push_back(us(middle - start) / calls);
          numeric.push_back(us(Clock::now() - middle) / calls);
        }
        return nb::make_tuple(median(exact), median(numeric));
      },
      "robot"_a, "configurations"_a, "calls"_a = 10,
      "For the bench: medians over ``configurations`` [µs] of the exact ∇m from the period's kinematics "
      "(the kinematic Hessian and the trace, docs/method.md §6) and of the numeric one (2n Jacobians), each "
      "the mean of ``calls`` calls timed in the core.");
}

}  // namespace cobot::python
