// The Python module solver._core: arrays in, arrays out (solver/compiled.py is its only user).
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "live_loop.hpp"
#include "run.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace cobot;

namespace {

using MatrixIn = nb::DRef<const Matrix>;

// A controller and what it carries between periods.
struct Core {
  explicit Core(std::shared_ptr<Robot> robot) : controller(std::move(robot)) {
    q = carried.previous_qd = Vector::Zero(controller.robot().nv());
  }
  Controller controller;
  Vector q;  // the period's configuration
  ControllerState carried;
};

std::string text(nb::handle value) { return nb::cast<std::string>(value); }

// A new array owning ``value``'s data (no copy through numpy).
template <class Array>
nb::object out(Array value) {
  return nb::cast(std::move(value), nb::rv_policy::move);
}

template <class Choice>
Choice choice(const std::string& name, const std::string& field,
              std::initializer_list<std::pair<const char*, Choice>> names) {
  for (const auto& [known, result] : names)
    if (name == known) return result;
  throw InvalidInput(field + ": unknown choice '" + name + "'");
}

// The parameters with ``values`` ({section: {key: value}}, as solver/terms declare them) applied.
Parameters parsed(Parameters p, nb::dict values) {
  for (auto [section_key, section_values] : values) {
    const std::string section = text(section_key);
    for (auto [key_handle, value] : nb::cast<nb::dict>(section_values)) {
      const std::string key = text(key_handle), field = section.empty() ? key : section + "." + key;
      const auto number = [&] { return nb::cast<double>(value); };
      const auto flag = [&] { return nb::cast<bool>(value); };
      if (field == "q_weight")
        p.tracking.q_weight = number();
      else if (field == "joint_limits.rho_i")
        p.joint_limits.rho_i = number();
      else if (field == "joint_limits.rho_s")
        p.joint_limits.rho_s = number();
      else if (field == "joint_limits.xi")
        p.joint_limits.xi = number();
      else if (field == "collision.enabled")
        p.collision.enabled = flag();
      else if (field == "collision.d_i")
        p.collision.d_i = number();
      else if (field == "collision.d_s")
        p.collision.d_s = number();
      else if (field == "collision.xi")
        p.collision.xi = number();
      else if (field == "relaxation.enabled")
        p.relaxation.enabled = flag();
      else if (field == "relaxation.t_rho")
        p.relaxation.t_rho = number();
      else if (field == "relaxation.q_low")
        p.relaxation.q_low = number();
      else if (field == "relaxation.q_high")
        p.relaxation.q_high = number();
      else if (field == "relaxation.profile")
        p.relaxation.profile = choice<Profile>(text(value), field, {{"log", Profile::log}, {"value", Profile::value}});
      else if (field == "relaxation.bound") {
        const auto bound = nb::cast<std::vector<double>>(value);
        require(bound.size() == 6, field + ": expected 6 numbers");
        for (int k = 0; k < 6; ++k) p.relaxation.bound[k] = bound[k];
      } else if (field == "manipulability.alpha")
        p.manipulability.alpha = number();
      else if (field == "manipulability.order")
        p.manipulability.order = nb::cast<int>(value);
      else if (field == "manipulability.approach")
        p.manipulability.approach =
            choice<Approach>(text(value), field, {{"linear", Approach::linear}, {"quadratic", Approach::quadratic}});
      else if (field == "manipulability.gradient")
        p.manipulability.analytic = choice<bool>(text(value), field, {{"analytic", true}, {"numeric", false}});
      else if (field == "human.beta")
        p.human.beta = number();
      else if (field == "human.approach")
        p.human.approach =
            choice<Approach>(text(value), field, {{"linear", Approach::linear}, {"quadratic", Approach::quadratic}});
      else if (field == "human.model")
        p.human.model = choice<GazeModel>(
            text(value), field, {{"ray", GazeModel::ray}, {"line", GazeModel::line}, {"cone", GazeModel::cone}});
      else if (field == "human.half_angle")
        p.human.half_angle = number();
      else if (field == "singularity.enabled")
        p.singularity.enabled = flag();
      else if (field == "singularity.m_slow")
        p.singularity.m_slow = number();
      else if (field == "singularity.m_stop")
        p.singularity.m_stop = number();
      else if (field == "ssm.enabled")
        p.ssm.enabled = flag();
      else if (field == "ssm.human_speed")
        p.ssm.human_speed = number();
      else if (field == "ssm.reaction_time")
        p.ssm.reaction_time = number();
      else if (field == "ssm.deceleration")
        p.ssm.deceleration = number();
      else if (field == "ssm.intrusion")
        p.ssm.intrusion = number();
      else if (field == "ssm.uncertainty")
        p.ssm.uncertainty = number();
      else
        throw InvalidInput(field + ": not a parameter of the compiled core");
    }
  }
  return p;
}

// step's inputs, in this order: q (n), the previous command (n), t, dt, duration, task scale,
// stopped periods, latched, force relaxation, secondary, whether there is a person, whether r(t)
// is known, the eyes (3), the gaze direction (3), then r(t + T) of every end effector: positions
// (3E), rotations (9E, row by row), then r(t) likewise; then the person: the monitor's previous
// scale, whether in a protective stop, the time clear in it, the resume scale, whether the
// velocities are measured, the part count, the estimate's uncertainty, and 9 parts
// (Human::kPartValues each, the first ``part count`` used). Booleans are 0 or 1.
constexpr int kPersonInputs = 7 + Human::kPartValues * Human::kMaxParts;
int input_size(const Robot& robot) { return 2 * robot.nv() + 10 + 6 + 24 * robot.tasks() + kPersonInputs; }

// The person's part of step's inputs into ``human`` and the carried state.
void read_person(const double* in, Human& human, ControllerState& carried) {
  carried.previous_ssm_scale = in[0];
  carried.protective = in[1] != 0.0;
  carried.clear_time = in[2];
  carried.resume_scale = in[3];
  human.measured = in[4] != 0.0;
  const double parts = in[5];
  require(parts >= 0 && parts <= Human::kMaxParts, "the person has 0 to 9 parts");
  human.parts = static_cast<int>(parts);
  human.uncertainty = in[6];
  for (int k = 0; k < human.parts; ++k) human.set_part(k, in + 7 + Human::kPartValues * k);
}

// ``parts`` (P, Human::kPartValues) into ``human``.
void read_parts(MatrixIn parts, Human& human) {
  require(parts.cols() == Human::kPartValues && parts.rows() <= Human::kMaxParts, "parts must be (P, 11), P ≤ 9");
  human.parts = static_cast<int>(parts.rows());
  for (int k = 0; k < human.parts; ++k) {
    const Eigen::Matrix<double, 1, Human::kPartValues> row = parts.row(k);
    human.set_part(k, row.data());
  }
}

// Copies the period's inputs into the workspace and the carried state; the period points at them.
Period period_of(Core& core, const double* in, MatrixIn obstacles) {
  Workspace& ws = core.controller.workspace();
  const int tasks = core.controller.robot().tasks(), n = core.controller.robot().nv();
  const Eigen::Map<const Vector> q(in, n), previous_qd(in + n, n);
  core.q = q;
  core.carried.previous_qd = previous_qd;
  in += 2 * n;
  Period period;
  period.t = in[0];
  period.dt = in[1];
  period.duration = in[2];
  period.task_scale = in[3];
  core.carried.stopped_periods = static_cast<int>(in[4]);
  core.carried.latched = in[5] != 0.0;
  period.force_relaxation = in[6] != 0.0;
  period.secondary = in[7] != 0.0;
  const bool human = in[8] != 0.0, references = in[9] != 0.0;
  ws.human.eye = Eigen::Map<const Vector3>(in + 10);
  ws.human.gaze = Eigen::Map<const Vector3>(in + 13);
  in += 16;
  const auto poses = [&](Matrix3x& positions, Matrix3x& rotations) {
    for (int k = 0; k < tasks; ++k) {
      positions.col(k) = Eigen::Map<const Vector3>(in + 3 * k);
      rotations.middleCols<3>(3 * k) =
          Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(in + 3 * tasks + 9 * k);
    }
    in += 12 * tasks;
  };
  poses(ws.target_positions, ws.target_rotations);
  poses(ws.reference_positions, ws.reference_rotations);
  read_person(in, ws.human, core.carried);
  ws.obstacles.assign(obstacles);
  period.target_positions = &ws.target_positions;
  period.target_rotations = &ws.target_rotations;
  period.reference_positions = references ? &ws.reference_positions : nullptr;
  period.reference_rotations = references ? &ws.reference_rotations : nullptr;
  period.obstacles = &ws.obstacles;
  period.human = human ? &ws.human : nullptr;
  return period;
}

using Inputs = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

Period checked_period(Core& core, const Inputs& inputs, MatrixIn obstacles) {
  require(inputs.shape(0) == static_cast<size_t>(input_size(core.controller.robot())),
          "inputs must have input_size() values");
  return period_of(core, inputs.data(), obstacles);
}

// step's outputs, in this order: qd (n), time scale, m, EE positions (3E), EE rotations (9E, row
// by row), J (6E × n, row by row), J_world (6 × n), each capsule's ends a, b (6B), gaze point and distance
// (4), the monitor's scale, the protective stop (whether in it, the time clear, the resume scale),
// then 12 numbers per pair: body, obstacle, distance, p_robot, p_obstacle,
// normal; then 14 + n per monitored pair: the same 12 (the obstacle: the person's part), v_h,
// v_max and nᵀ J_p (n).
int output_size(const Robot& robot, int pairs, int monitored) {
  const int n = robot.nv(), tasks = robot.tasks();
  return n + 2 + 12 * tasks + 6 * tasks * n + 6 * n + 6 * robot.bodies() + 4 + 4 + 12 * pairs + (14 + n) * monitored;
}

// 12 numbers per pair: body, obstacle, distance, p_robot, p_obstacle, normal.
template <class Put>
void put_pair(const Pairs& p, int k, double*& out, const Put& put) {
  *out++ = p.body[k];
  *out++ = p.obstacle[k];
  *out++ = p.distance[k];
  put(p.p_robot.col(k).transpose());
  put(p.p_obstacle.col(k).transpose());
  put(p.normal.col(k).transpose());
}

void write_outputs(const Workspace& ws, const ControllerState& carried, double* out) {
  const KinematicState& s = ws.state;
  const auto put = [&out](const auto& values) {  // row by row
    using Rows = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    Eigen::Map<Rows>(out, values.rows(), values.cols()) = values;
    out += values.size();
  };
  put(ws.qd.transpose());
  *out++ = ws.time_scale;
  *out++ = s.m;
  put(s.ee_position.transpose());
  for (Eigen::Index k = 0; k < s.ee_position.cols(); ++k) put(s.ee_rotation.middleCols<3>(3 * k));
  put(s.J);
  put(s.J_world);
  for (Eigen::Index b = 0; b < s.capsule_a.cols(); ++b) {
    put(s.capsule_a.col(b).transpose());
    put(s.capsule_b.col(b).transpose());
  }
  put(ws.info.gaze_point.transpose());
  *out++ = ws.info.gaze_distance;
  *out++ = ws.ssm_scale;
  *out++ = carried.protective;
  *out++ = carried.clear_time;
  *out++ = carried.resume_scale;
  if (ws.info.pairs)
    for (int k = 0; k < ws.info.pairs->count; ++k) put_pair(*ws.info.pairs, k, out, put);
  if (ws.info.separation) {
    const Separation& s = *ws.info.separation;
    for (int k = 0; k < s.pairs.count; ++k) {
      put_pair(s.pairs, k, out, put);
      *out++ = s.human_speed[k];
      *out++ = s.allowed[k];
      put(s.rows.row(k));
    }
  }
}

// The live loop and the parameters last given to it (the base new values apply to).
struct Live {
  Live(std::shared_ptr<Robot> robot, double dt, double spin)
      : loop(robot, dt, spin), parameters(Controller(robot).parameters()) {}
  LiveLoop loop;
  Parameters parameters;
};

// Packed obstacles, checked as the loop will read them.
Matrix checked_obstacles(MatrixIn rows) {
  Obstacles check;
  check.assign(rows);
  return rows;
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "The compiled controller period (docs/method.md); solver/compiled.py drives it.";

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

  nb::class_<Core>(m, "Controller")
      .def(nb::init<std::shared_ptr<Robot>>(), "robot"_a)
      .def(
          "configure",
          [](Core& core, nb::dict values) { core.controller.configure(parsed(core.controller.parameters(), values)); },
          "values"_a, "Applies {section: {key: value}}, all or nothing (ValueError naming the field).")
      .def(
          "step",
          [](Core& core, const Inputs& inputs, MatrixIn obstacles,
             nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu> out) {
            const Period period = checked_period(core, inputs, obstacles);
            const Status status = core.controller.step(core.q, period, core.carried);
            const Workspace& ws = core.controller.workspace();
            const Info& info = ws.info;
            const int pairs = info.pairs ? info.pairs->count : 0;
            const int monitored = info.separation ? info.separation->pairs.count : 0;
            require(out.shape(0) >= static_cast<size_t>(output_size(core.controller.robot(), pairs, monitored)),
                    "out is shorter than output_size()");
            write_outputs(ws, core.carried, out.data());
            return nb::make_tuple(status_name(status), core.carried.stopped_periods, core.carried.latched,
                                  info.pairs ? pairs : -1, info.has_gaze, info.hessian_clipped,
                                  info.separation ? monitored : -1);
          },
          "inputs"_a, "obstacles"_a, "out"_a,
          "One period from ``inputs`` (input_size() values) and the obstacles (29 values each); writes qd, "
          "the time scale, m, the kinematics, the gaze point, the monitor's scale, the pairs and the monitored "
          "pairs into ``out`` and returns (status, stopped periods, latched, pair count or -1, whether the gaze "
          "term ran, eigenvalues clipped or -1, monitored pair count or -1).")
      .def(
          "run",
          [](Core& core, const std::vector<Trajectory>& trajectories, const Vector& q0, double dt, int steps,
             MatrixIn obstacles, bool has_human, const Vector& eye, const Vector& gaze, MatrixIn parts, bool measured,
             MatrixIn offsets, MatrixIn velocities) {
            require(eye.size() == 3 && gaze.size() == 3, "eye and gaze must hold 3 values");
            require(offsets.cols() == 3 && velocities.cols() == 3, "offsets and velocities must be (N + 1, 3)");
            Scene scene;
            scene.obstacles.assign(obstacles);
            scene.has_human = has_human;
            scene.human = {eye, gaze};
            read_parts(parts, scene.human);
            scene.human.measured = measured;
            scene.offsets = offsets.transpose();
            scene.velocities = velocities.transpose();
            const Follower follower(trajectories);
            Run r;
            {
              nb::gil_scoped_release released;
              r = run(core.controller, follower, q0, dt, steps, std::move(scene));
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
            return rows;
          },
          "trajectories"_a, "q0"_a, "dt"_a, "steps"_a, "obstacles"_a, "has_human"_a, "eye"_a, "gaze"_a, "parts"_a,
          "measured"_a, "offsets"_a, "velocities"_a,
          "A whole offline run (core/run.hpp) from rest at ``q0``: ``steps`` periods following one trajectory per "
          "end effector among the scenario's obstacles (29 values each) and, when ``has_human``, the person at "
          "``eye`` looking along ``gaze`` with ``parts`` (a, b, radius, velocity, spread: 11 values each) at t = 0, "
          "moved by "
          "``offsets[k]`` at period k and at ``velocities[k]`` when ``measured`` ((N + 1, 3) each). Returns the "
          "result's rows as arrays, the statuses and the periods with clipped eigenvalues.")
      .def(
          "input_size", [](const Core& core) { return input_size(core.controller.robot()); },
          "The length of step's ``inputs``.")
      .def(
          "output_size",
          [](const Core& core, int pairs, int monitored) {
            return output_size(core.controller.robot(), pairs, monitored);
          },
          "pairs"_a, "monitored"_a = 0,
          "The length of step's ``out`` for at most ``pairs`` obstacle pairs and ``monitored`` robot–person pairs.")
      .def(
          "assemble",
          [](Core& core, const Inputs& inputs, MatrixIn obstacles, int rung) -> nb::object {
            const Period period = checked_period(core, inputs, obstacles);
            if (!core.controller.assemble(core.q, period, core.carried, rung)) return nb::none();
            const QpProblem& p = core.controller.workspace().problem;
            nb::dict problem;
            problem["H"] = out(Matrix(p.H()));
            problem["g"] = out(Vector(p.g()));
            problem["A"] = out(Matrix(p.A()));
            problem["b"] = out(Vector(p.b()));
            problem["C"] = out(Matrix(p.C()));
            problem["u"] = out(Vector(p.u()));
            problem["lower"] = out(Vector(p.lower()));
            problem["upper"] = out(Vector(p.upper()));
            return problem;
          },
          "inputs"_a, "obstacles"_a, "rung"_a,
          "For tests: the QP of fallback rung ``rung`` (0 to 4; 5: the protective stop's) as step assembles "
          "it, or None when a term cannot form its block.")
      .def(
          "inject_fault",
          [](Core& core, const std::string& kind, double value, long calls) {
            SolverFault& fault = core.controller.workspace().solver.fault;
            fault.kind = choice<SolverFault::Kind>(kind, "kind",
                                                   {{"none", SolverFault::Kind::none},
                                                    {"fail", SolverFault::Kind::fail},
                                                    {"value", SolverFault::Kind::value}});
            fault.value = value;
            fault.calls = calls;
          },
          "kind"_a, "value"_a = 0.0, "calls"_a = -1,
          "For tests: the next ``calls`` solves (all while negative) fail (``fail``) or return ``value`` "
          "everywhere (``value``); ``none`` solves again.");

  nb::list statuses;
  for (int k = 0; k <= static_cast<int>(Status::fault_latched); ++k)
    statuses.append(status_name(static_cast<Status>(k)));
  m.attr("STATUSES") = statuses;
  m.attr("LIVE_ROW_FIXED") = LiveRow::kFixed;

  // Every method that waits for the loop's mailbox or thread releases the GIL first.
  nb::class_<Live>(m, "LiveLoop")
      .def(nb::init<std::shared_ptr<Robot>, double, double>(), "robot"_a, "dt"_a, "spin"_a = 0.0)
      .def_prop_ro("dt", [](const Live& live) { return live.loop.dt(); })
      .def_prop_ro("row_size", [](const Live& live) { return live.loop.row_size(); })
      .def_prop_ro("alive", [](const Live& live) { return live.loop.alive(); })
      .def_prop_ro("scheduling", [](const Live& live) { return std::string(live.loop.scheduling()); })
      .def(
          "set_parameters",
          [](Live& live, nb::dict values) {
            Parameters parameters = parsed(live.parameters, values);
            check(parameters);
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = live.loop.inputs(in);
            in->parameters = parameters;
            in->parameters_changed = true;
            live.parameters = parameters;
          },
          "values"_a,
          "Applies {section: {key: value}} from the next period, all or nothing (ValueError naming the field).")
      .def(
          "set_scene",
          [](Live& live, MatrixIn obstacles, MatrixIn parts, bool human, const Vector3& eye, const Vector3& gaze,
             bool measured, double uncertainty) {
            require(parts.cols() == Human::kPartValues && parts.rows() <= Human::kMaxParts,
                    "parts: expected (P, 11), P ≤ 9");
            require(std::isfinite(uncertainty) && uncertainty >= 0, "uncertainty: expected a number ≥ 0");
            Matrix scene = checked_obstacles(obstacles), body = parts;
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = live.loop.inputs(in);
            in->obstacles.swap(scene);
            in->parts.swap(body);
            in->human = human;
            in->eye = eye;
            in->gaze = gaze;
            in->measured = measured;
            in->uncertainty = uncertainty;
            in->scene_changed = true;
          },
          "obstacles"_a, "parts"_a, "human"_a, "eye"_a, "gaze"_a, "measured"_a, "uncertainty"_a,
          "The period's obstacles (29 values each) and the person: their body's parts (a, b, radius, velocity, "
          "spread: 11 values each), whether the period sees them, the eyes and gaze, whether the velocities are "
          "``measured``, and the estimate's position uncertainty [m]; each period sweeps the parts for the damper "
          "and monitors them.")
      .def(
          "set_motion",
          [](Live& live, std::uint64_t sequence, bool running, int steps, std::optional<Trajectory> trajectory,
             double leg_time, bool goal_mode, std::optional<Vector> q, std::optional<Vector> previous_qd,
             int stopped_periods, bool latched, double previous_ssm_scale, bool protective, double clear_time,
             double resume_scale, double pace, double sim_time) {
            require(steps >= 0, "steps: expected a count ≥ 0");
            std::optional<FollowerState> state;
            if (q) {
              require(q->size() == live.loop.nv(), "q: one value per joint");
              state = FollowerState::at_rest(*q);
              if (previous_qd) {
                require(previous_qd->size() == live.loop.nv(), "previous_qd: one value per joint");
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
            const auto lock = live.loop.inputs(in);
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
          [](Live& live, bool back_and_forth) {
            nb::gil_scoped_release release;
            LiveInputs* in;
            const auto lock = live.loop.inputs(in);
            in->back_and_forth = back_and_forth;
            in->loop_mode_changed = true;
          },
          "back_and_forth"_a)
      .def("start",
           [](Live& live) {
             nb::gil_scoped_release release;
             live.loop.start();
           })
      .def("stop",
           [](Live& live) {
             nb::gil_scoped_release release;
             live.loop.stop();
           })
      .def(
          "run_periods",
          [](Live& live, int periods) {
            nb::gil_scoped_release release;
            live.loop.run_periods(periods);
          },
          "periods"_a, "For tests: runs ``periods`` periods now, without the clock (the thread must not run).")
      .def(
          "take_rows",
          [](Live& live) {
            std::vector<double> rows;
            std::int64_t dropped = 0;
            LiveStatus status;
            {
              nb::gil_scoped_release release;
              status = live.loop.take_rows(rows, dropped);
            }
            const int width = live.loop.row_size();
            Matrix table = Eigen::Map<Matrix>(rows.data(), static_cast<Eigen::Index>(rows.size() / width), width);
            return nb::make_tuple(out(std::move(table)), status.motion_sequence, status.legs, status.running, dropped);
          },
          "The rows since the last call (one per period, LiveRow's layout), the last motion change taken, the legs "
          "travelled back since, whether it plays, and the rows dropped since start.")
      .def(
          "timings",
          [](const Live& live, int count) {
            std::vector<double> starts;
            LiveTimings counts;
            {
              nb::gil_scoped_release release;
              counts = live.loop.timings(count, starts);
            }
            return nb::make_tuple(
                out(Vector(Eigen::Map<Vector>(starts.data(), static_cast<Eigen::Index>(starts.size())))),
                counts.periods, counts.missed, counts.overruns, counts.faults);
          },
          "count"_a,
          "(the starts [s, steady clock] of the last ``count`` periods, periods, missed periods, overruns, faults).");

  m.def(
      "closest_points_swept",
      [](const Vector3& a1, const Vector3& b1, const Vector3& a2, const Vector3& b2, const Vector3& w) {
        Vector3 c1, c2;
        closest_points_swept(a1, b1, a2, b2, w, c1, c2);
        return nb::make_tuple(out(Vector(c1)), out(Vector(c2)));
      },
      "a1"_a, "b1"_a, "a2"_a, "b2"_a, "w"_a,
      "For tests: the closest points of segment a1–b1 and the parallelogram swept by a2–b2 along w.");
}
