// The arrays of numbers the core exchanges with a caller (solver/compiled.py, a C++ program):
// each one's fields by name, offset and shape, declared once here. The core reads and writes
// them through these offsets; Python finds every field by its name (solver._core's layouts).
#pragma once

#include <string>
#include <vector>

namespace cobot {

struct Field {
  std::string name;
  int offset;
  std::vector<int> shape;  // numpy's: () one number, (n,) a vector, (r, c) row by row, …
};

// Fields laid end to end; add returns the new field's offset.
class ArrayLayout {
 public:
  int add(std::string name, std::vector<int> shape = {}) {
    int count = 1;
    for (int extent : shape) count *= extent;
    fields_.push_back({std::move(name), size_, std::move(shape)});
    size_ += count;
    return fields_.back().offset;
  }
  int size() const { return size_; }
  const std::vector<Field>& fields() const { return fields_; }

 private:
  std::vector<Field> fields_;
  int size_ = 0;
};

// One obstacle (Obstacles::assign); rotation row by row.
struct ObstacleRow {
  ArrayLayout layout;
  const int shape = layout.add("shape"), a = layout.add("a", {3}), b = layout.add("b", {3}),
            radius = layout.add("radius"), center = layout.add("center", {3}), size = layout.add("size", {3}),
            rotation = layout.add("rotation", {3, 3}), velocity = layout.add("velocity", {3}),
            sweep = layout.add("sweep", {3});
};
const ObstacleRow& obstacle_row();

// One part of the person's body (Human::set_parts): segment ends, radius, velocity [m/s] and
// spread ½‖v_b − v_a‖ [m/s].
struct PartRow {
  ArrayLayout layout;
  const int a = layout.add("a", {3}), b = layout.add("b", {3}), radius = layout.add("radius"),
            velocity = layout.add("velocity", {3}), spread = layout.add("spread");
};
const PartRow& part_row();

// One (robot capsule, obstacle) pair (Pairs): indices, surface distance, closest points, normal.
struct PairRow {
  ArrayLayout layout;
  const int body = layout.add("body"), obstacle = layout.add("obstacle"), distance = layout.add("distance"),
            p_robot = layout.add("p_robot", {3}), p_obstacle = layout.add("p_obstacle", {3}),
            normal = layout.add("normal", {3});
};
const PairRow& pair_row();

// A monitored robot–person pair (Separation): the pair, the person's approach speed v_h, the
// speed the robot may approach at, and the row nᵀJ_p.
struct MonitoredRow {
  explicit MonitoredRow(int nv) : nv(nv) {}
  const int nv;
  ArrayLayout layout;
  const int pair = layout.add("pair", {pair_row().layout.size()}), human_speed = layout.add("human_speed"),
            allowed = layout.add("allowed"), row = layout.add("row", {nv});
};

// A period's inputs to a caller's step (booleans 0 or 1): the configuration and the carried
// state, the period, the person's eyes and gaze, r(t + T) and r(t) of every end effector, then
// the person's body (kMaxParts rows of PartRow, the first ``part_count`` used).
struct StepInputs {
  StepInputs(int nv, int tasks, int max_parts) : nv(nv), tasks(tasks), max_parts(max_parts) {}
  const int nv, tasks, max_parts;
  ArrayLayout layout;
  const int q = layout.add("q", {nv}), previous_qd = layout.add("previous_qd", {nv}), t = layout.add("t"),
            dt = layout.add("dt"), duration = layout.add("duration"), task_scale = layout.add("task_scale"),
            stopped_periods = layout.add("stopped_periods"), latched = layout.add("latched"),
            force_relaxation = layout.add("force_relaxation"), secondary = layout.add("secondary"),
            has_human = layout.add("has_human"), has_references = layout.add("has_references"),
            eye = layout.add("eye", {3}), gaze = layout.add("gaze", {3}),
            target_positions = layout.add("target_positions", {tasks, 3}),
            target_rotations = layout.add("target_rotations", {tasks, 3, 3}),
            reference_positions = layout.add("reference_positions", {tasks, 3}),
            reference_rotations = layout.add("reference_rotations", {tasks, 3, 3}),
            previous_ssm_scale = layout.add("previous_ssm_scale"), protective = layout.add("protective"),
            clear_time = layout.add("clear_time"), resume_scale = layout.add("resume_scale"),
            measured = layout.add("measured"), part_count = layout.add("part_count"),
            uncertainty = layout.add("uncertainty"), parts = layout.add("parts", {max_parts, part_row().layout.size()});
};

// What a caller's step writes: the command and the carried state, the kinematics (rotations
// row by row) and the gaze point; then PairRow for every pair and MonitoredRow for every
// monitored pair.
struct StepOutputs {
  StepOutputs(int nv, int tasks, int bodies) : nv(nv), tasks(tasks), bodies(bodies) {}
  const int nv, tasks, bodies;
  ArrayLayout layout;
  const int qd = layout.add("qd", {nv}), time_scale = layout.add("time_scale"), m = layout.add("m"),
            ee_position = layout.add("ee_position", {tasks, 3}), ee_rotation = layout.add("ee_rotation", {tasks, 3, 3}),
            J = layout.add("J", {6 * tasks, nv}), J_world = layout.add("J_world", {6, nv}),
            capsule_ends = layout.add("capsule_ends", {bodies, 2, 3}), gaze_point = layout.add("gaze_point", {3}),
            gaze_distance = layout.add("gaze_distance"), ssm_scale = layout.add("ssm_scale"),
            protective = layout.add("protective"), clear_time = layout.add("clear_time"),
            resume_scale = layout.add("resume_scale");
};

// One period of the live loop as the session shows it (LiveLoop::measure): the motion, the
// status, the metrics (m/m_max, the gaze distance, the view angle, the obstacle distance, the
// deviation from r(t), S and S_p: NaN without them), the monitor's scale, the end effector and
// its reference, the gaze point, the monitored closest pair's robot and person points (NaN:
// none), the protective stop, then q and qd.
struct LiveRow {
  explicit LiveRow(int nv) : nv(nv) {}
  const int nv;
  ArrayLayout layout;
  const int sequence = layout.add("sequence"), legs = layout.add("legs"), running = layout.add("running"),
            t = layout.add("t"), leg_time = layout.add("leg_time"), status = layout.add("status"),
            time_scale = layout.add("time_scale"), solve_time_us = layout.add("solve_time_us"),
            stopped_periods = layout.add("stopped_periods"), latched = layout.add("latched"),
            m_ratio = layout.add("m_ratio"), gaze_distance = layout.add("gaze_distance"),
            view_angle = layout.add("view_angle"), obstacle_distance = layout.add("obstacle_distance"),
            deviation = layout.add("deviation"), separation = layout.add("separation"),
            protective_distance = layout.add("protective_distance"), ssm_scale = layout.add("ssm_scale"),
            p_ee = layout.add("p_ee", {3}), R_ee = layout.add("R_ee", {3, 3}),
            reference_position = layout.add("reference_position", {3}),
            reference_rotation = layout.add("reference_rotation", {3, 3}), gaze_point = layout.add("gaze_point", {3}),
            robot_point = layout.add("robot_point", {3}), person_point = layout.add("person_point", {3}),
            protective = layout.add("protective"), clear_time = layout.add("clear_time"),
            resume_scale = layout.add("resume_scale"), q = layout.add("q", {nv}), qd = layout.add("qd", {nv}),
            q_command = layout.add("q_command", {nv}), contact_force = layout.add("contact_force"),
            contact_with = layout.add("contact_with");
};

}  // namespace cobot
