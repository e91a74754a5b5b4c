#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

void bind_robot(nb::module_& m) {
  nb::class_<Robot>(m, "Robot")
      .def(
          "__init__",
          [](Robot* robot, const std::string& urdf_path, const std::vector<std::string>& joints,
             const std::vector<std::string>& ee_frames, const Eigen::VectorXi& capsule_joints, MatrixIn capsule_a,
             MatrixIn capsule_b, const Vector& capsule_radii, const Vector& q_min, const Vector& q_max,
             const Vector& v_max, const Vector& a_max, double m_max) {
            require(capsule_a.cols() == 3 && capsule_b.cols() == 3, "capsule ends must be (B, 3)");
            RobotDescription description{urdf_path,
                                         joints,
                                         ee_frames,
                                         capsule_joints,
                                         capsule_a.transpose(),
                                         capsule_b.transpose(),
                                         capsule_radii,
                                         q_min,
                                         q_max,
                                         v_max,
                                         a_max,
                                         m_max};
            new (robot) Robot(description);
          },
          "urdf_path"_a, "joints"_a, "ee_frames"_a, "capsule_joints"_a, "capsule_a"_a, "capsule_b"_a, "capsule_radii"_a,
          "q_min"_a, "q_max"_a, "v_max"_a, "a_max"_a, "m_max"_a)
      .def_prop_ro("nv", &Robot::nv);
}

}  // namespace cobot::python
