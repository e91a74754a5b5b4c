// The MuJoCo plant (core/plant/mujoco_plant.hpp) over the model and data of solver/plant.py's
// MujocoPlant, and the PlantFailure it raises.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/vector.h>

#include "../plant/mujoco_plant.hpp"
#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

// The plant with the Python objects whose memory it steps, kept alive as long as it is.
struct PythonPlant {
  nb::object model, data;
  std::unique_ptr<MujocoPlant> plant;
};

namespace {

template <class Struct>
Struct* address(const nb::object& object) {
  return reinterpret_cast<Struct*>(nb::cast<std::uintptr_t>(object.attr("_address")));
}

}  // namespace

Plant* plant_of(nb::handle plant) { return plant.is_none() ? nullptr : nb::cast<PythonPlant&>(plant).plant.get(); }

void bind_plant(nb::module_& m) {
  m.attr("MUJOCO_VERSION") = mjVERSION_HEADER;
  nb::exception<PlantFailure>(m, "PlantFailure", PyExc_RuntimeError);
  nb::class_<PythonPlant>(m, "MujocoPlant")
      .def(
          "__init__",
          [](PythonPlant* self, nb::object model, nb::object data, const Vector& q0, double dt, int substeps,
             int latency_steps, double gain, MatrixIn noise, const std::vector<int>& robot_geoms,
             const std::vector<int>& moving_mocap, MatrixIn moving_center, MatrixIn moving_velocity,
             const std::vector<int>& part_mocap) {
            require(moving_center.cols() == 3 && moving_velocity.cols() == 3,
                    "moving_center and moving_velocity must be (M, 3)");
            MujocoPlantSettings settings{dt,
                                         substeps,
                                         latency_steps,
                                         gain,
                                         noise,
                                         robot_geoms,
                                         moving_mocap,
                                         moving_center.transpose(),
                                         moving_velocity.transpose(),
                                         part_mocap};
            new (self) PythonPlant{model, data, nullptr};
            self->plant = std::make_unique<MujocoPlant>(address<const mjModel>(model), address<mjData>(data),
                                                        std::move(settings), q0);
          },
          "model"_a, "data"_a, "q0"_a, "dt"_a, "substeps"_a, "latency_steps"_a, "gain"_a, "noise"_a, "robot_geoms"_a,
          "moving_mocap"_a, "moving_center"_a, "moving_velocity"_a, "part_mocap"_a,
          "A plant stepping ``data`` of ``model`` (mujoco.MjModel and MjData, built by solver/plant.py) from "
          "rest at ``q0``: ``substeps`` physics steps a period of ``dt``, the servos ``latency_steps`` steps "
          "behind, the joint estimate's gain, the encoders' noise of each reading in turn ((reads, n)), the "
          "robot's geoms, the moving obstacles' mocap bodies, centres and velocities, and the person's parts' "
          "mocap bodies.");
}

}  // namespace cobot::python
