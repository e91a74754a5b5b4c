// Hooks for tests: the QP a rung assembles, injected solver faults, the QP solver on a given
// problem, the swept-segment distance.
#include <nanobind/stl/string.h>

#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

void bind_testing(nb::module_& m, nb::class_<Core>& controller) {
  controller
      .def(
          "assemble",
          [](Core& core, const ArrayIn& inputs, MatrixIn obstacles, int rung) -> nb::object {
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

  m.def(
      "solve_qp",
      [](MatrixIn H, const Vector& g, MatrixIn A, const Vector& b, MatrixIn C, const Vector& u, const Vector& lower,
         const Vector& upper) -> nb::object {
        const auto n = static_cast<int>(g.size());
        require(H.rows() == n && H.cols() == n && A.cols() == n && C.cols() == n && lower.size() == n &&
                    upper.size() == n && A.rows() == b.size() && C.rows() == u.size(),
                "inconsistent QP dimensions");
        QpProblem problem;
        problem.start(n, static_cast<int>(b.size()), static_cast<int>(u.size()));
        problem.H() = H;
        problem.g() = g;
        problem.A() = A;
        problem.b() = b;
        problem.C() = C;
        problem.u() = u;
        problem.lower() = lower;
        problem.upper() = upper;
        QpSolver solver;
        Vector z(n);
        if (!solver.solve(problem, z)) return nb::none();
        return out(std::move(z));
      },
      "H"_a, "g"_a, "A"_a, "b"_a, "C"_a, "u"_a, "lower"_a, "upper"_a,
      "For tests: the core's QpSolver (screened rows, ProxQP) on this QP from a cold start; None when "
      "it fails.");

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

}  // namespace cobot::python
