#include "../live_loop.hpp"

#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>

#include <cstdint>
#include <optional>
#include <vector>

#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

void bind_live_loop(nb::module_& m) {
  // Every method that waits for the loop's mailbox or thread releases the GIL first.
  nb::class_<LiveLoop>(m, "LiveLoop")
      .def(nb::init<std::shared_ptr<Robot>, double, double>(), "robot"_a, "dt"_a, "spin"_a = 0.0)
      .def_prop_ro("dt", &LiveLoop::dt)
      .def_prop_ro("alive", &LiveLoop::alive)
      .def_prop_ro("scheduling", [](const LiveLoop& loop) { return std::string(loop.scheduling()); })
      .def(
          "row_fields", [](const LiveLoop& loop) { return fields(loop.row_layout().layout); },
          "A row of take_rows: {name: (offset, shape)}.")
      .def(
          "set_parameters",
          [](LiveLoop& loop, const Parameters& parameters) {
            check(parameters);
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = loop.inputs(in);
            in->parameters = parameters;
            in->parameters_changed = true;
          },
          "parameters"_a, "Applies ``parameters`` from the next period, or raises ValueError naming the field.")
      .def(
          "set_scene",
          [](LiveLoop& loop, MatrixIn obstacles, MatrixIn parts, bool human, const Vector3& eye, const Vector3& gaze,
             bool measured, double uncertainty, bool replace_plant, nb::handle plant_object) {
            std::shared_ptr<Plant> plant = plant_of(plant_object);
            Obstacles checked_obstacles;
            checked_obstacles.assign(obstacles);
            Human checked_human;
            checked_human.set_parts(parts);
            require(std::isfinite(uncertainty) && uncertainty >= 0, "uncertainty: expected a number ≥ 0");
            Matrix scene = obstacles, body = parts;
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = loop.inputs(in);
            in->obstacles.swap(scene);
            in->parts.swap(body);
            in->human = human;
            in->eye = eye;
            in->gaze = gaze;
            in->measured = measured;
            in->uncertainty = uncertainty;
            in->scene_changed = true;
            if (replace_plant) {
              in->plant.swap(plant);  // the plant replaced, if not yet taken, is freed below without the lock
              in->plant_changed = true;
            }
          },
          "obstacles"_a, "parts"_a, "human"_a, "eye"_a, "gaze"_a, "measured"_a, "uncertainty"_a,
          "replace_plant"_a = false, "plant"_a = nb::none(),
          "The period's obstacles (obstacle_fields() each) and the person: their body's parts (part_fields() "
          "each), whether the period sees them, the eyes and gaze, whether the velocities are ``measured``, and "
          "the estimate's position uncertainty [m]; each period sweeps the parts for the damper and monitors them. "
          "With ``replace_plant`` the commands drive ``plant`` (a MujocoPlant, built for these obstacles, the "
          "scene's first; None: the kinematic plant) from the period that takes the scene.")
      .def(
          "set_motion",
          [](LiveLoop& loop, std::uint64_t sequence, bool running, int steps, std::optional<Trajectory> trajectory,
             double leg_time, bool goal_mode, std::optional<Vector> q, std::optional<Vector> previous_qd,
             int stopped_periods, bool latched, double previous_ssm_scale, bool protective, double clear_time,
             double resume_scale, double pace, double sim_time) {
            require(steps >= 0, "steps: expected a count ≥ 0");
            std::optional<FollowerState> state;
            if (q) {
              require(q->size() == loop.nv(), "q: one value per joint");
              state = FollowerState::at_rest(*q);
              if (previous_qd) {
                require(previous_qd->size() == loop.nv(), "previous_qd: one value per joint");
                state->controller.previous_qd = *previous_qd;
              }
              state->controller.stopped_periods = stopped_periods;
              state->controller.latched = latched;
              state->controller.previous_ssm_scale = previous_ssm_scale;
              state->controller.protective = protective;
              state->controller.clear_time = clear_time;
              state->controller.resume_scale = resume_scale;
              state->pace = pace;
            }
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = loop.inputs(in);
            in->motion_sequence = sequence;
            in->running = running;
            in->steps += steps;
            if (trajectory) {
              in->trajectory = std::move(trajectory);
              in->leg_time = leg_time;
              in->goal_mode = goal_mode;
            }
            if (state) {
              in->state = std::move(state);
              in->sim_time = sim_time;
            }
            in->motion_changed = true;
          },
          "sequence"_a, "running"_a, "steps"_a = 0, "trajectory"_a = nb::none(), "leg_time"_a = 0.0,
          "goal_mode"_a = false, "q"_a = nb::none(), "previous_qd"_a = nb::none(), "stopped_periods"_a = 0,
          "latched"_a = false, "previous_ssm_scale"_a = 1.0, "protective"_a = false, "clear_time"_a = 0.0,
          "resume_scale"_a = 1.0, "pace"_a = 1.0, "sim_time"_a = 0.0,
          "From the next period: play or pause and ``steps`` single periods; with ``trajectory`` a new one to follow "
          "from ``leg_time``; with ``q`` a new state: the configuration, the controller's carried "
          "command, stopped periods, latch, monitor's scale and protective stop, the pace, at ``sim_time``.")
      .def(
          "set_loop_mode",
          [](LiveLoop& loop, bool back_and_forth) {
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = loop.inputs(in);
            in->back_and_forth = back_and_forth;
            in->loop_mode_changed = true;
          },
          "back_and_forth"_a)
      .def("start", &LiveLoop::start, nb::call_guard<nb::gil_scoped_release>())
      .def("stop", &LiveLoop::stop, nb::call_guard<nb::gil_scoped_release>())
      .def("run_periods", &LiveLoop::run_periods, "periods"_a, nb::call_guard<nb::gil_scoped_release>(),
           "For tests: runs ``periods`` periods now, without the clock (the thread must not run).")
      .def(
          "take_rows",
          [](LiveLoop& loop) {
            std::vector<double> rows;
            std::int64_t dropped = 0;
            LiveStatus status;
            {
              nb::gil_scoped_release release;
              status = loop.take_rows(rows, dropped);
            }
            const int width = loop.row_layout().layout.size();
            Matrix table = Eigen::Map<Matrix>(rows.data(), static_cast<Eigen::Index>(rows.size() / width), width);
            return nb::make_tuple(out(std::move(table)), status.motion_sequence, status.legs, status.running, dropped);
          },
          "The rows since the last call (one per period, row_fields()), the last motion change taken, the legs "
          "travelled back since, whether it plays, and the rows dropped since start.")
      .def(
          "timings",
          [](const LiveLoop& loop, int count) {
            std::vector<double> starts;
            LiveTimings counts;
            {
              nb::gil_scoped_release release;
              counts = loop.timings(count, starts);
            }
            return nb::make_tuple(
                out(Vector(Eigen::Map<Vector>(starts.data(), static_cast<Eigen::Index>(starts.size())))),
                counts.periods, counts.missed, counts.overruns, counts.faults);
          },
          "count"_a,
          "(the starts [s, steady clock] of the last ``count`` periods, periods, missed periods, overruns, faults).");
}

}  // namespace cobot::python
