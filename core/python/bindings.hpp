// The Python module solver._core, one file per domain: robot.cpp, trajectory.cpp,
// parameters.cpp, controller.cpp, live_loop.cpp, plant.cpp, testing.cpp, bench.cpp (solver/compiled.py is its
// only user).
#pragma once

#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <initializer_list>
#include <memory>
#include <string>
#include <utility>

#include "../controller.hpp"
#include "../layout.hpp"
#include "../plant.hpp"

namespace cobot::python {

namespace nb = nanobind;

using MatrixIn = nb::DRef<const Matrix>;
using Array = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using ArrayIn = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// A new array owning ``value``'s data (no copy through numpy).
template <class Values>
nb::object out(Values value) {
  return nb::cast(std::move(value), nb::rv_policy::move);
}

// {name: (offset, shape)} of ``layout``'s fields: how Python finds each one.
inline nb::dict fields(const ArrayLayout& layout) {
  nb::dict result;
  for (const Field& field : layout.fields()) {
    nb::list shape;
    for (int extent : field.shape) shape.append(extent);
    result[field.name.c_str()] = nb::make_tuple(field.offset, nb::tuple(shape));
  }
  return result;
}

// The choice named ``name`` among ``names``; InvalidInput naming ``field`` otherwise.
template <class Choice>
Choice choice(const std::string& name, const std::string& field,
              std::initializer_list<std::pair<const char*, Choice>> names) {
  for (const auto& [known, result] : names)
    if (name == known) return result;
  throw InvalidInput(field + ": unknown choice '" + name + "'");
}

// A controller and what it carries between periods, with the layouts of step's arrays.
struct Core {
  explicit Core(std::shared_ptr<Robot> robot);
  Controller controller;
  Vector q;  // the period's configuration
  ControllerState carried;
  const StepInputs inputs;
  const StepOutputs outputs;
  const MonitoredRow monitored;
};

// The period of ``core`` from ``inputs`` (core.inputs' layout) and the obstacles (obstacle_row()
// each), copied into the workspace and the carried state.
Period checked_period(Core& core, const ArrayIn& inputs, MatrixIn obstacles);

void bind_robot(nb::module_& m);
void bind_trajectory(nb::module_& m);
void bind_parameters(nb::module_& m);
nb::class_<Core> bind_controller(nb::module_& m);
void bind_live_loop(nb::module_& m);
void bind_plant(nb::module_& m);
// The plant of a MujocoPlant object (plant.cpp), null for None.
std::shared_ptr<Plant> plant_of(nb::handle plant);
void bind_testing(nb::module_& m, nb::class_<Core>& controller);
void bind_bench(nb::module_& m);

}  // namespace cobot::python
