// One control period: kinematics → terms → QP → a safe command (docs/method.md §12), as
// solver/controller.py: the joint box with the acceleration limits, the singularity guard,
// speed and separation monitoring, the person among the obstacles, the fallback ladder, the
// latch, the clipping, and joints without a reading.
#pragma once

#include <array>
#include <memory>

#include "terms/collision.hpp"
#include "terms/human.hpp"
#include "terms/joint_limits.hpp"
#include "terms/manipulability.hpp"
#include "terms/relaxation.hpp"
#include "terms/singularity.hpp"
#include "terms/ssm.hpp"
#include "terms/tracking.hpp"

namespace cobot {

// ok, speed and separation monitoring or the guard slowing the task, the person stopping the
// robot, or the fallback that ran.
enum class Status {
  ok,
  ssm_slowdown,
  protective_stop,
  singularity_slowdown,
  singularity_stop,
  relaxed,
  tracking_only,
  task_scaled,
  stopped,
  fault_latched
};

const char* status_name(Status status);

inline constexpr double kFeasibilityTolerance = 1e-6;  // largest constraint violation accepted from the solver
inline constexpr int kLatchPeriods = 50;               // consecutive "stopped" periods after which the fault latches
// The protective stop (docs/method.md §10.1), as solver/controller.py's CLEAR_MARGIN, CLEAR_DWELL
// and RESUME_TIME: it holds until the person has been clear by the margin [m] for the dwell [s];
// the task then comes back over the resume time [s].
inline constexpr double kClearMargin = 0.05;
inline constexpr double kClearDwell = 0.5;
inline constexpr double kResumeTime = 0.5;

// What the controller carries from one period to the next (solver/controller.py's
// previous_qd, previous_ssm_scale, stopped_periods, latched, protective, clear_time and
// resume_scale).
struct ControllerState {
  Vector previous_qd;
  double previous_ssm_scale = 1.0;  // speed and separation monitoring's s of the last period
  int stopped_periods = 0;
  bool latched = false;
  bool protective = false;    // in a protective stop
  double clear_time = 0.0;    // [s] the person has been clear for, in a protective stop
  double resume_scale = 1.0;  // the task's scale coming back after a protective stop
};

// Every term's parameters, by scenario section.
struct Parameters {
  TrackingParameters tracking;              // ""
  JointLimitsParameters joint_limits;       // "joint_limits"
  CollisionParameters collision;            // "collision"
  RelaxationParameters relaxation;          // "relaxation"
  ManipulabilityParameters manipulability;  // "manipulability"
  HumanAwarenessParameters human;           // "human"
  SingularityParameters singularity;        // "singularity"
  SpeedSeparationParameters ssm;            // "ssm"
};

// Raises InvalidInput naming the first field that is not finite, out of its domain or
// breaks a rule across fields (the rules of solver/terms' check methods).
void check(const Parameters& parameters);

// Every matrix a period uses, created once per controller: the core allocates nothing in a period
// once the sizes are known (the obstacle count, the row count of the QP). ProxQP does: its warm
// update copies the vectors into temporaries, its refactorisations and a cold start (as
// solver/qp.py makes a new solver then) allocate (docs/benchmark.md's profile).
struct Workspace {
  explicit Workspace(const Robot& robot);

  KinematicState state;
  Matrix3x target_positions, target_rotations;        // (3, E), (3, 3E): r(t + T) of every end effector
  Matrix3x reference_positions, reference_rotations;  // r(t), likewise
  Obstacles obstacles;                                // the binding's copy of a single period's obstacles
  Obstacles scene;                   // the given ones and the person's parts, swept (Controller::scene)
  const Obstacles* given = nullptr;  // this period's obstacles as its caller gave them
  Human human;
  Vector lower, upper;  // the period's box on qd
  Vector qd, z;
  QpProblem problem;
  QpSolver solver;
  Info info;
  double time_scale = 1.0;  // the caller's pace of the last period: the guard's s times the monitor's
  double ssm_scale = 1.0;   // speed and separation monitoring's s of the last period
};

// The terms, in the order of solver/terms' TERM_CLASSES, with their parameters, and the period.
class Controller {
 public:
  explicit Controller(std::shared_ptr<const Robot> robot);

  const Robot& robot() const { return *robot_; }
  Workspace& workspace() { return workspace_; }
  const Workspace& workspace() const { return workspace_; }

  Parameters parameters() const;
  // Checks ``parameters`` and applies them all, or raises and changes nothing.
  void configure(const Parameters& parameters);

  Tracking tracking;
  JointLimits joint_limits;
  CollisionAvoidance obstacle_avoidance;
  Relaxation relaxation;
  Manipulability manipulability;
  HumanAwareness gaze;
  SingularityGuard singularity;
  SpeedSeparation ssm;

  // The command of one period from configuration ``q`` into workspace().qd; ``period``'s
  // arrays point into the workspace. Raises InvalidInput for wrong sizes only: a NaN state
  // gives a safe command, never an error.
  Status step(const Vector& q, Period period, ControllerState& state);

  // The kinematics at ``q`` into workspace().state, as step computes them first; raises
  // InvalidInput for a wrong size.
  const KinematicState& kinematics(const Vector& q);

  // The QP of fallback rung ``rung`` (0: the period as given; 5: the protective stop's) at ``q``,
  // assembled into workspace().problem as step would; false when a term cannot form its block.
  bool assemble(const Vector& q, Period period, const ControllerState& state, int rung);

 private:
  struct Scales {
    double guard = 1.0;    // the singularity guard's
    double monitor = 1.0;  // speed and separation monitoring's
    double alone = 1.0;    // the period's task scale as it would be without the person
  };
  // The period with the box, the person among the obstacles, both scales and the separation
  // filled in, the protective stop watched; the scales.
  Scales begin(const Vector& q, Period& period, ControllerState& state);
  // Enters, holds or leaves the protective stop from the person's clearance (docs/method.md §10.1).
  void watch_protective(const Period& period, const Separation* watch, ControllerState& state);
  // The protective stop's period: the QP that holds the task, else qd = 0.
  Status hold(const Period& period);
  // ``period``'s obstacles and the person's parts, each swept over the prediction horizon
  // ssm.reaction_time and moving at the person's measured velocity (docs/method.md §4, §9).
  void scene(Period& period);
  Status fallback_ladder(const Period& period, double alone_scale, ControllerState& state);
  bool build(const Period& period);
  bool solve(const Period& period);

  std::shared_ptr<const Robot> robot_;
  Kinematics kinematics_;
  Workspace workspace_;
  std::array<Term*, 8> terms_;
};

}  // namespace cobot
