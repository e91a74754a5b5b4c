// Every term's parameter struct as a Python class whose attributes are the scenario keys:
// solver/compiled.py sets them from the Python terms' values, which declare every parameter
// (its default, range and meaning); the core's defaults and check() are held to those by a test.
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>

#include "bindings.hpp"

namespace cobot::python {

using namespace nb::literals;

namespace {

// A choice parameter as its scenario string, read and written through ``names``.
template <class Struct, class Choice, std::size_t N>
void choice_property(nb::class_<Struct>& cls, const char* name, Choice Struct::* member, const char* field,
                     const std::array<std::pair<const char*, Choice>, N>& names) {
  cls.def_prop_rw(
      name,
      [member, names](const Struct& values) {
        for (const auto& [known, value] : names)
          if (values.*member == value) return std::string(known);
        return std::string("?");
      },
      [member, names, field](Struct& values, const std::string& text) {
        for (const auto& [known, value] : names)
          if (text == known) {
            values.*member = value;
            return;
          }
        throw InvalidInput(std::string(field) + ": unknown choice '" + text + "'");
      });
}

constexpr std::array<std::pair<const char*, Approach>, 2> kApproaches{
    {{"linear", Approach::linear}, {"quadratic", Approach::quadratic}}};

}  // namespace

void bind_parameters(nb::module_& m) {
  nb::class_<TrackingParameters>(m, "TrackingParameters").def_rw("q_weight", &TrackingParameters::q_weight);
  nb::class_<JointLimitsParameters>(m, "JointLimitsParameters")
      .def_rw("rho_i", &JointLimitsParameters::rho_i)
      .def_rw("rho_s", &JointLimitsParameters::rho_s)
      .def_rw("xi", &JointLimitsParameters::xi);
  nb::class_<CollisionParameters>(m, "CollisionParameters")
      .def_rw("enabled", &CollisionParameters::enabled)
      .def_rw("d_i", &CollisionParameters::d_i)
      .def_rw("d_s", &CollisionParameters::d_s)
      .def_rw("xi", &CollisionParameters::xi);
  nb::class_<RelaxationParameters> relaxation(m, "RelaxationParameters");
  relaxation.def_rw("enabled", &RelaxationParameters::enabled)
      .def_rw("t_rho", &RelaxationParameters::t_rho)
      .def_rw("q_low", &RelaxationParameters::q_low)
      .def_rw("q_high", &RelaxationParameters::q_high)
      .def_prop_rw(
          "bound",
          [](const RelaxationParameters& values) {
            std::array<double, 6> bound;
            for (int k = 0; k < 6; ++k) bound[k] = values.bound[k];
            return bound;
          },
          [](RelaxationParameters& values, const std::array<double, 6>& bound) {
            for (int k = 0; k < 6; ++k) values.bound[k] = bound[k];
          });
  choice_property(relaxation, "profile", &RelaxationParameters::profile, "relaxation.profile",
                  std::array<std::pair<const char*, Profile>, 2>{{{"log", Profile::log}, {"value", Profile::value}}});
  nb::class_<ManipulabilityParameters> manipulability(m, "ManipulabilityParameters");
  manipulability.def_rw("alpha", &ManipulabilityParameters::alpha).def_rw("order", &ManipulabilityParameters::order);
  choice_property(manipulability, "approach", &ManipulabilityParameters::approach, "manipulability.approach",
                  kApproaches);
  choice_property(manipulability, "gradient", &ManipulabilityParameters::analytic, "manipulability.gradient",
                  std::array<std::pair<const char*, bool>, 2>{{{"analytic", true}, {"numeric", false}}});
  nb::class_<HumanAwarenessParameters> human(m, "HumanAwarenessParameters");
  human.def_rw("beta", &HumanAwarenessParameters::beta).def_rw("half_angle", &HumanAwarenessParameters::half_angle);
  choice_property(human, "approach", &HumanAwarenessParameters::approach, "human.approach", kApproaches);
  choice_property(human, "model", &HumanAwarenessParameters::model, "human.model",
                  std::array<std::pair<const char*, GazeModel>, 3>{
                      {{"ray", GazeModel::ray}, {"line", GazeModel::line}, {"cone", GazeModel::cone}}});
  nb::class_<SingularityParameters>(m, "SingularityParameters")
      .def_rw("enabled", &SingularityParameters::enabled)
      .def_rw("m_slow", &SingularityParameters::m_slow)
      .def_rw("m_stop", &SingularityParameters::m_stop);
  nb::class_<SpeedSeparationParameters>(m, "SpeedSeparationParameters")
      .def_rw("enabled", &SpeedSeparationParameters::enabled)
      .def_rw("human_speed", &SpeedSeparationParameters::human_speed)
      .def_rw("reaction_time", &SpeedSeparationParameters::reaction_time)
      .def_rw("deceleration", &SpeedSeparationParameters::deceleration)
      .def_rw("intrusion", &SpeedSeparationParameters::intrusion)
      .def_rw("uncertainty", &SpeedSeparationParameters::uncertainty);

  // By scenario section, in the order the controller stacks the terms: SECTIONS maps each
  // section to its attribute.
  nb::class_<Parameters> parameters(m, "Parameters");
  parameters.def(nb::init<>());
  nb::dict sections;
  const auto section = [&](const char* name, const char* attribute, auto member) {
    parameters.def_rw(attribute, member);
    sections[name] = attribute;
  };
  section("", "tracking", &Parameters::tracking);
  section("joint_limits", "joint_limits", &Parameters::joint_limits);
  section("collision", "collision", &Parameters::collision);
  section("relaxation", "relaxation", &Parameters::relaxation);
  section("manipulability", "manipulability", &Parameters::manipulability);
  section("human", "human", &Parameters::human);
  section("singularity", "singularity", &Parameters::singularity);
  section("ssm", "ssm", &Parameters::ssm);
  m.attr("SECTIONS") = sections;
  m.def("check", &check, "parameters"_a,
        "Raises ValueError naming the first field out of its range or breaking a rule across fields.");
}

}  // namespace cobot::python
