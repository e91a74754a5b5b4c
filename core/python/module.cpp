#include "bindings.hpp"

NB_MODULE(_core, m) {
  using namespace cobot::python;
  m.doc() = "The compiled controller period (docs/method.md); solver/compiled.py drives it.";
  bind_robot(m);
  bind_trajectory(m);
  bind_parameters(m);
  nb::class_<Core> controller = bind_controller(m);
  bind_live_loop(m);
  bind_plant(m);
  bind_testing(m, controller);
  bind_bench(m);
}
