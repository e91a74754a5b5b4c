#include "../trajectory.hpp"

#include <vector>

#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

void bind_trajectory(nb::module_& m) {
  nb::class_<Trajectory>(m, "Trajectory")
      .def(
          "__init__",
          [](Trajectory* trajectory, MatrixIn start_rotations, MatrixIn start_translations, MatrixIn goal_rotations,
             MatrixIn goal_translations, const Vector& durations) {
            const Eigen::Index count = durations.size();
            require(start_rotations.rows() == 3 * count && goal_rotations.rows() == 3 * count &&
                        start_rotations.cols() == 3 && goal_rotations.cols() == 3,
                    "rotations must be (3S, 3): one 3 × 3 block per segment");
            require(start_translations.rows() == count && goal_translations.rows() == count &&
                        start_translations.cols() == 3 && goal_translations.cols() == 3,
                    "translations must be (S, 3)");
            std::vector<Segment> segments;
            for (Eigen::Index k = 0; k < count; ++k)
              segments.emplace_back(Pose{start_rotations.middleRows<3>(3 * k), start_translations.row(k).transpose()},
                                    Pose{goal_rotations.middleRows<3>(3 * k), goal_translations.row(k).transpose()},
                                    durations[k]);
            new (trajectory) Trajectory(std::move(segments));
          },
          "start_rotations"_a, "start_translations"_a, "goal_rotations"_a, "goal_translations"_a, "durations"_a,
          "The segments' start and goal poses (rotations stacked (3S, 3), translations (S, 3)) and durations [s].")
      .def_prop_ro("duration", &Trajectory::duration)
      .def(
          "sample",
          [](const Trajectory& trajectory, double t) {
            const Pose pose = trajectory.sample(t);
            return nb::make_tuple(out(Matrix(pose.rotation)), out(Vector(pose.translation)));
          },
          "t"_a, "r(t) as (rotation, translation).")
      .def("reversed", &Trajectory::reversed, "The same path travelled back.");
}

}  // namespace cobot::python
