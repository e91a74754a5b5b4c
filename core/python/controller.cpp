#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/vector.h>

#include "../run.hpp"
#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

namespace {

// ``values`` (row by row) at ``out + offset``.
template <class Values>
void put(double* out, int offset, const Values& values) {
  using Rows = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<Rows>(out + offset, values.rows(), values.cols()) = values;
}

// Pair ``k`` of ``pairs`` at ``out``, as pair_row() lays it out.
void put_pair(const Pairs& pairs, int k, double* out) {
  const PairRow& f = pair_row();
  out[f.body] = pairs.body[k];
  out[f.obstacle] = pairs.obstacle[k];
  out[f.distance] = pairs.distance[k];
  put(out, f.p_robot, pairs.p_robot.col(k).transpose());
  put(out, f.p_obstacle, pairs.p_obstacle.col(k).transpose());
  put(out, f.normal, pairs.normal.col(k).transpose());
}

// The outputs of step into ``out`` (core.outputs' layout, then the pairs and the monitored pairs).
void write_outputs(const Core& core, double* out) {
  const Workspace& ws = core.controller.workspace();
  const KinematicState& s = ws.state;
  const StepOutputs& f = core.outputs;
  put(out, f.qd, ws.qd.transpose());
  out[f.time_scale] = ws.time_scale;
  out[f.m] = s.m;
  put(out, f.ee_position, s.ee_position.transpose());
  for (Eigen::Index k = 0; k < s.ee_position.cols(); ++k)
    put(out, f.ee_rotation + 9 * k, s.ee_rotation.middleCols<3>(3 * k));
  put(out, f.J, s.J);
  put(out, f.J_world, s.J_world);
  for (Eigen::Index b = 0; b < s.capsule_a.cols(); ++b) {
    put(out, f.capsule_ends + 6 * b, s.capsule_a.col(b).transpose());
    put(out, f.capsule_ends + 6 * b + 3, s.capsule_b.col(b).transpose());
  }
  put(out, f.gaze_point, ws.info.gaze_point.transpose());
  out[f.gaze_distance] = ws.info.gaze_distance;
  out[f.ssm_scale] = ws.ssm_scale;
  out[f.protective] = core.carried.protective;
  out[f.clear_time] = core.carried.clear_time;
  out[f.resume_scale] = core.carried.resume_scale;
  out += f.layout.size();
  if (ws.info.pairs)
    for (int k = 0; k < ws.info.pairs->count; ++k, out += pair_row().layout.size()) put_pair(*ws.info.pairs, k, out);
  if (ws.info.separation) {
    const Separation& separation = *ws.info.separation;
    const MonitoredRow& g = core.monitored;
    for (int k = 0; k < separation.pairs.count; ++k, out += g.layout.size()) {
      put_pair(separation.pairs, k, out + g.pair);
      out[g.human_speed] = separation.human_speed[k];
      out[g.allowed] = separation.allowed[k];
      put(out, g.row, separation.rows.row(k));
    }
  }
}

}  // namespace

Core::Core(std::shared_ptr<Robot> robot)
    : controller(robot),
      inputs(robot->nv(), robot->tasks(), Human::kMaxParts),
      outputs(robot->nv(), robot->tasks(), robot->bodies()),
      monitored(robot->nv()) {
  q = carried.previous_qd = Vector::Zero(robot->nv());
}

Period checked_period(Core& core, const ArrayIn& inputs, MatrixIn obstacles) {
  const StepInputs& f = core.inputs;
  require(inputs.shape(0) == static_cast<size_t>(f.layout.size()), "inputs must have input_fields()' size");
  const double* in = inputs.data();
  Workspace& ws = core.controller.workspace();
  const int n = f.nv, tasks = f.tasks;
  core.q = Eigen::Map<const Vector>(in + f.q, n);
  ControllerState& carried = core.carried;
  carried.previous_qd = Eigen::Map<const Vector>(in + f.previous_qd, n);
  carried.stopped_periods = static_cast<int>(in[f.stopped_periods]);
  carried.latched = in[f.latched] != 0.0;
  carried.previous_ssm_scale = in[f.previous_ssm_scale];
  carried.protective = in[f.protective] != 0.0;
  carried.clear_time = in[f.clear_time];
  carried.resume_scale = in[f.resume_scale];
  Period period;
  period.t = in[f.t];
  period.dt = in[f.dt];
  period.duration = in[f.duration];
  period.task_scale = in[f.task_scale];
  period.force_relaxation = in[f.force_relaxation] != 0.0;
  period.secondary = in[f.secondary] != 0.0;
  using Rotation = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  for (int k = 0; k < tasks; ++k) {
    ws.target_positions.col(k) = Eigen::Map<const Vector3>(in + f.target_positions + 3 * k);
    ws.target_rotations.middleCols<3>(3 * k) = Eigen::Map<const Rotation>(in + f.target_rotations + 9 * k);
    ws.reference_positions.col(k) = Eigen::Map<const Vector3>(in + f.reference_positions + 3 * k);
    ws.reference_rotations.middleCols<3>(3 * k) = Eigen::Map<const Rotation>(in + f.reference_rotations + 9 * k);
  }
  ws.human.eye = Eigen::Map<const Vector3>(in + f.eye);
  ws.human.gaze = Eigen::Map<const Vector3>(in + f.gaze);
  ws.human.measured = in[f.measured] != 0.0;
  ws.human.uncertainty = in[f.uncertainty];
  const double parts = in[f.part_count];
  require(parts >= 0 && parts <= f.max_parts, "the person has 0 to 9 parts");
  const int width = part_row().layout.size();
  ws.human.set_parts(Eigen::Map<const Matrix>(in + f.parts, static_cast<Eigen::Index>(parts), width));
  ws.obstacles.assign(obstacles);
  const bool references = in[f.has_references] != 0.0;
  period.target_positions = &ws.target_positions;
  period.target_rotations = &ws.target_rotations;
  period.reference_positions = references ? &ws.reference_positions : nullptr;
  period.reference_rotations = references ? &ws.reference_rotations : nullptr;
  period.obstacles = &ws.obstacles;
  period.human = in[f.has_human] != 0.0 ? &ws.human : nullptr;
  return period;
}

nb::class_<Core> bind_controller(nb::module_& m) {
  m.def("obstacle_fields", [] { return fields(obstacle_row().layout); }, "An obstacle's row: {name: (offset, shape)}.");
  m.def("part_fields", [] { return fields(part_row().layout); }, "A body part's row: {name: (offset, shape)}.");
  m.def(
      "pair_fields", [] { return fields(pair_row().layout); }, "A pair's row in step's out: {name: (offset, shape)}.");
  nb::list statuses;
  for (int k = 0; k <= static_cast<int>(Status::fault_latched); ++k)
    statuses.append(status_name(static_cast<Status>(k)));
  m.attr("STATUSES") = statuses;
  nb::dict shapes;
  shapes["sphere"] = static_cast<int>(Shape::sphere);
  shapes["capsule"] = static_cast<int>(Shape::capsule);
  shapes["box"] = static_cast<int>(Shape::box);
  m.attr("SHAPES") = shapes;  // an obstacle row's "shape"

  nb::class_<Core> cls(m, "Controller");
  cls.def(nb::init<std::shared_ptr<Robot>>(), "robot"_a)
      .def(
          "parameters", [](const Core& core) { return core.controller.parameters(); }, "The parameters in use.")
      .def(
          "configure", [](Core& core, const Parameters& parameters) { core.controller.configure(parameters); },
          "parameters"_a, "Checks ``parameters`` and applies them all, or raises ValueError naming the field.")
      .def(
          "input_fields", [](const Core& core) { return fields(core.inputs.layout); },
          "step's inputs: {name: (offset, shape)}.")
      .def(
          "output_fields", [](const Core& core) { return fields(core.outputs.layout); },
          "The start of step's out: {name: (offset, shape)}; then pair_fields() per pair.")
      .def(
          "monitored_fields", [](const Core& core) { return fields(core.monitored.layout); },
          "A monitored pair's row in step's out, after the pairs: {name: (offset, shape)}.")
      .def(
          "step",
          [](Core& core, const ArrayIn& inputs, MatrixIn obstacles, Array out) {
            const Period period = checked_period(core, inputs, obstacles);
            const Status status = core.controller.step(core.q, period, core.carried);
            const Info& info = core.controller.workspace().info;
            const int pairs = info.pairs ? info.pairs->count : 0;
            const int monitored = info.separation ? info.separation->pairs.count : 0;
            const int size = core.outputs.layout.size() + pair_row().layout.size() * pairs +
                             core.monitored.layout.size() * monitored;
            require(out.shape(0) >= static_cast<size_t>(size), "out is shorter than the period's outputs");
            write_outputs(core, out.data());
            return nb::make_tuple(status_name(status), core.carried.stopped_periods, core.carried.latched,
                                  info.pairs ? pairs : -1, info.has_gaze, info.hessian_clipped,
                                  info.separation ? monitored : -1);
          },
          "inputs"_a, "obstacles"_a, "out"_a,
          "One period from ``inputs`` (input_fields()) and the obstacles (obstacle_fields() each); writes the "
          "outputs (output_fields(), then the pairs and the monitored pairs) into ``out`` and returns (status, "
          "stopped periods, latched, pair count or -1, whether the gaze term ran, eigenvalues clipped or -1, "
          "monitored pair count or -1).")
      .def(
          "run",
          [](Core& core, const std::vector<Trajectory>& trajectories, const Vector& q0, double dt, int steps,
             MatrixIn obstacles, bool has_human, const Vector& eye, const Vector& gaze, MatrixIn parts, bool measured,
             MatrixIn offsets, MatrixIn velocities, nb::object plant_object) {
            require(eye.size() == 3 && gaze.size() == 3, "eye and gaze must hold 3 values");
            require(offsets.cols() == 3 && velocities.cols() == 3, "offsets and velocities must be (N + 1, 3)");
            Scene scene;
            scene.obstacles.assign(obstacles);
            scene.has_human = has_human;
            scene.human = {eye, gaze};
            scene.human.set_parts(parts);
            scene.human.measured = measured;
            scene.offsets = offsets.transpose();
            scene.velocities = velocities.transpose();
            const Follower follower(trajectories);
            const std::shared_ptr<Plant> plant = plant_of(plant_object);
            Run r;
            {
              nb::gil_scoped_release released;
              r = run(core.controller, follower, q0, dt, steps, std::move(scene), plant.get());
            }
            nb::list status;
            for (Status s : r.status) status.append(status_name(s));
            nb::dict rows;
            rows["t"] = out(std::move(r.t));
            rows["q"] = out(std::move(r.q));
            rows["qd"] = out(std::move(r.qd));
            rows["ee_position"] = out(std::move(r.ee_position));
            rows["ref_position"] = out(std::move(r.ref_position));
            rows["ref_orientation"] = out(std::move(r.ref_orientation));
            rows["manipulability"] = out(std::move(r.manipulability));
            rows["gaze_distance"] = out(std::move(r.gaze_distance));
            rows["min_obstacle_distance"] = out(std::move(r.min_obstacle_distance));
            rows["human_separation"] = out(std::move(r.human_separation));
            rows["protective_distance"] = out(std::move(r.protective_distance));
            rows["view_angle"] = out(std::move(r.view_angle));
            rows["speed_scale"] = out(std::move(r.speed_scale));
            rows["solve_time_us"] = out(std::move(r.solve_time_us));
            rows["status"] = status;
            rows["hessian_clipped_periods"] = r.hessian_clipped_periods;
            if (plant != nullptr) {
              rows["q_command"] = out(std::move(r.q_command));
              rows["contact_force"] = out(std::move(r.contact_force));
              rows["contact_with"] = out(std::move(r.contact_with));
            }
            return rows;
          },
          "trajectories"_a, "q0"_a, "dt"_a, "steps"_a, "obstacles"_a, "has_human"_a, "eye"_a, "gaze"_a, "parts"_a,
          "measured"_a, "offsets"_a, "velocities"_a, "plant"_a = nb::none(),
          "A whole offline run (core/run.hpp) from rest at ``q0``: ``steps`` periods following one trajectory per "
          "end effector among the scenario's obstacles (obstacle_fields() each) and, when ``has_human``, the "
          "person at ``eye`` looking along ``gaze`` with ``parts`` (part_fields() each) at t = 0, moved by "
          "``offsets[k]`` at period k and at ``velocities[k]`` when ``measured`` ((N + 1, 3) each). Returns the "
          "result's rows as arrays, the statuses and the periods with clipped eigenvalues; on a ``plant`` (a "
          "MujocoPlant; None: the kinematic one) the commands drive it, and q_command, contact_force and "
          "contact_with (geom ids, -1 for none) come back too.");
  return cls;
}

}  // namespace cobot::python
