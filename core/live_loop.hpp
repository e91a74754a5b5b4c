// The live control loop (docs/method.md §13): a thread of its own that runs one period of the live
// session every dt on absolute deadlines, holding no Python lock while it waits and steps.
//
// Python writes the loop's inputs into a mailbox (LiveInputs, under a mutex the loop only
// try-locks at the start of a period) and reads what every period produced from a ring of rows
// (layout.hpp's LiveRow) and the loop's timing from a ring of period starts, both lock-free with one writer,
// the loop: the loop never waits for a Python thread, which the OS may have descheduled while it
// held a lock (priority inversion: measured, it delayed 1 kHz periods by up to 27 ms). Everything that is not per
// period (playing the person's motion, the tracker's timeout, the velocity estimated from drags) stays in Python, which
// writes its outcome here.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "controller.hpp"
#include "follower.hpp"
#include "layout.hpp"
#include "plant.hpp"

namespace cobot {

// What Python sets; each part is taken by the loop at the start of the next period once written.
struct LiveInputs {
  // The motion: play or pause, single steps; a new trajectory (a reset, a goal); a new state.
  bool motion_changed = false;
  std::uint64_t motion_sequence = 0;  // counts motion changes, echoed in every row
  bool running = false;
  int steps = 0;                         // single periods to run while paused
  std::optional<Trajectory> trajectory;  // none: the loop keeps its own, and its clock
  double leg_time = 0.0;
  bool goal_mode = false;              // a goal's segment, followed once; else the scenario's trajectory
  std::optional<FollowerState> state;  // none: the loop keeps its own
  double sim_time = 0.0;
  bool loop_mode_changed = false;
  bool back_and_forth = true;  // at the trajectory's end: travel it back, else stop

  // The scene: the obstacles (packed as Obstacles::assign takes them, 29 numbers a row) and the
  // person as the period of solver/compiled.py gives them to the core: their body's parts
  // (Human::kPartValues numbers a row: a, b, radius, velocity, spread) and the estimate's
  // uncertainty, which each period sweeps for the damper and monitors (Controller::scene,
  // SpeedSeparation::monitor).
  bool scene_changed = false;
  Matrix obstacles, parts;
  bool human = false;  // whether the period sees a person (not while stale)
  Vector3 eye = Vector3::Zero(), gaze = Vector3::UnitX();
  bool measured = false;     // whether the person's velocities are measured
  double uncertainty = 0.0;  // [m]

  bool parameters_changed = false;
  Parameters parameters;

  // What the commands drive: a plant (docs/method.md §15), or none for the kinematic one.
  bool plant_changed = false;
  std::shared_ptr<Plant> plant;
};

// Where the loop is, for Python: the last motion change it took, the legs it has travelled back
// since, and whether it plays.
struct LiveStatus {
  std::uint64_t motion_sequence = 0;
  std::int64_t legs = 0;
  bool running = false;
};

// Timing of the periods so far: counts, and the start of each of the last kTimings periods.
struct LiveTimings {
  std::int64_t periods = 0;
  std::int64_t missed = 0;    // periods that began after the next period's deadline, or were dropped
  std::int64_t overruns = 0;  // times the loop fell more than kMaxCatchUp periods behind and dropped them
  std::int64_t faults = 0;    // periods that raised (a defect: the period never should)
};

class LiveLoop {
 public:
  static constexpr int kMaxCatchUp = 10;    // late periods run back to back before deadlines are dropped
  static constexpr int kTimings = 1 << 17;  // period starts kept: timings() gives the last half (65 s at 1 kHz)
  static constexpr int kRows = 1 << 13;     // rows kept for Python (8 s at 1 kHz)

  // ``dt`` [s] is the period; ``spin`` [s] how long before each deadline the thread stops
  // sleeping and spins (0: it only sleeps).
  LiveLoop(std::shared_ptr<const Robot> robot, double dt, double spin);
  ~LiveLoop();
  LiveLoop(const LiveLoop&) = delete;
  LiveLoop& operator=(const LiveLoop&) = delete;

  double dt() const { return dt_; }
  int nv() const { return robot_->nv(); }
  const LiveRow& row_layout() const { return row_layout_; }

  // The mailbox, under its lock (Python releases the GIL while it waits for it).
  std::unique_lock<std::mutex> inputs(LiveInputs*& inputs);

  void start();
  void stop();
  bool alive() const { return thread_.joinable() && !stopping_; }
  // The scheduling the thread got: "fifo" (real-time), "nice" (raised priority) or "normal".
  const char* scheduling() const { return scheduling_; }

  // For tests and the benchmark: runs ``periods`` periods now, on the caller's thread, without
  // the clock (the thread must not run).
  void run_periods(int periods);

  // The loop's status, then the rows produced since the last call (oldest first) into ``rows``;
  // ``dropped``: the rows lost since start because Python had not read kRows rows.
  // One reader at a time.
  LiveStatus take_rows(std::vector<double>& rows, std::int64_t& dropped);
  // The counts, and the starts [s, steady clock] of the last ``count`` periods (oldest first).
  LiveTimings timings(int count, std::vector<double>& starts) const;

 private:
  void run();
  void period();
  void take_inputs();
  void measure(Status status, double solve_time_us, const Contact& contact);
  Contact drive_plant();
  void publish_row();
  void publish_status();

  std::shared_ptr<const Robot> robot_;
  const double dt_;
  const std::chrono::nanoseconds period_, spin_;

  // The mailbox.
  std::mutex inputs_mutex_;
  LiveInputs inputs_;

  // The loop's own state: only the loop's thread touches it (or run_periods, while it is stopped).
  Controller controller_;
  std::optional<Trajectory> trajectory_;  // the leg travelled now
  std::optional<Follower> follower_;      // none until Python gives a trajectory
  FollowerState state_;
  double sim_time_ = 0.0;
  Pose reference_;
  Obstacles obstacles_, person_;  // the scene's obstacles; the person's parts, still (the separation measured)
  Pairs pairs_;
  Human human_;
  std::shared_ptr<Plant> plant_;  // none: the kinematic plant
  Vector reading_;                // the plant's joints read for the next period
  Human plant_person_;            // the person's parts where the plant last put them
  bool has_human_ = false, goal_mode_ = false, back_and_forth_ = true, running_ = false;
  int steps_ = 0;
  std::int64_t legs_ = 0;
  std::uint64_t motion_sequence_ = 0;
  LiveRow row_layout_;
  std::vector<double> row_;

  // The rows for Python: a single-producer single-consumer ring.
  std::vector<double> rows_;
  std::atomic<std::int64_t> written_{0}, read_{0}, dropped_{0};
  std::mutex reader_mutex_;  // between Python threads only
  // The status, as a sequence lock: odd while the loop writes it.
  std::atomic<std::uint64_t> status_version_{0}, status_sequence_{0};
  std::atomic<std::int64_t> status_legs_{0};
  std::atomic<bool> status_running_{false};

  // Timing: period starts [ns, steady clock] in a ring, and the counts.
  std::unique_ptr<std::atomic<std::int64_t>[]> starts_;
  std::atomic<std::int64_t> periods_{0}, missed_{0}, overruns_{0}, faults_{0};

  std::thread thread_;
  std::atomic<bool> stopping_{false};
  const char* scheduling_ = "normal";
};

}  // namespace cobot
