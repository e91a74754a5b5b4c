// The MuJoCo plant (core/plant/mujoco_plant.hpp) over the model and data of solver/plant.py's
// MujocoPlant, and the PlantFailure it raises.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/vector.h>

#include "../plant/mujoco_plant.hpp"
#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

// The plant, shared with a live loop that drives it.
struct PythonPlant {
  std::shared_ptr<MujocoPlant> plant;
};

namespace {

template <class Struct>
const Struct* address(const nb::object& object) {
  return reinterpret_cast<const Struct*>(nb::cast<std::uintptr_t>(object.attr("_address")));
}

}  // namespace

std::shared_ptr<Plant> plant_of(nb::handle plant) {
  return plant.is_none() ? nullptr : nb::cast<PythonPlant&>(plant).plant;
}

void bind_plant(nb::module_& m) {
  m.attr("MUJOCO_VERSION") = mjVERSION_HEADER;
  nb::exception<PlantFailure>(m, "PlantFailure", PyExc_RuntimeError);
  nb::class_<PythonPlant>(m, "MujocoPlant")
      .def(
          "__init__",
          [](PythonPlant* self, nb::object model, nb::object data, const Vector& q0, double dt, int substeps,
             int latency_steps, double gain, MatrixIn noise, double noise_sigma, std::uint64_t seed,
             const std::vector<int>& robot_geoms, const std::vector<int>& moving_mocap, MatrixIn moving_center,
             MatrixIn moving_velocity, const std::vector<int>& part_mocap, const std::vector<int>& obstacle_mocap) {
            require(moving_center.cols() == 3 && moving_velocity.cols() == 3,
                    "moving_center and moving_velocity must be (M, 3)");
            MujocoPlantSettings settings;
            settings.dt = dt;
            settings.substeps = substeps;
            settings.latency_steps = latency_steps;
            settings.gain = gain;
            settings.noise = noise;
            settings.noise_sigma = noise_sigma;
            settings.seed = seed;
            settings.robot_geoms = robot_geoms;
            settings.moving_mocap = moving_mocap;
            settings.moving_center = moving_center.transpose();
            settings.moving_velocity = moving_velocity.transpose();
            settings.part_mocap = part_mocap;
            settings.obstacle_mocap = obstacle_mocap;
            new (self) PythonPlant{
                std::make_shared<MujocoPlant>(address<mjModel>(model), address<mjData>(data), std::move(settings), q0)};
          },
          "model"_a, "data"_a, "q0"_a, "dt"_a, "substeps"_a, "latency_steps"_a, "gain"_a, "noise"_a, "noise_sigma"_a,
          "seed"_a, "robot_geoms"_a, "moving_mocap"_a, "moving_center"_a, "moving_velocity"_a, "part_mocap"_a,
          "obstacle_mocap"_a,
          "A plant stepping a copy of ``data`` of ``model`` (mujoco.MjModel and MjData, built by "
          "solver/plant.py) from rest at ``q0``: ``substeps`` physics steps a period of ``dt``, the servos "
          "``latency_steps`` steps behind, the joint estimate's gain, the encoders' noise of the first readings "
          "((reads, n)) and then drawn with ``noise_sigma`` from ``seed``, the robot's geoms, the moving "
          "obstacles' mocap bodies, centres and velocities, the person's parts' mocap bodies and every "
          "obstacle's (placed from a live scene).");
}

}  // namespace cobot::python
