# The compiled core (core/): the library cobot_core and the extension module solver._core built on
# it, by scikit-build-core from `pip install -e .`, against the headers and libraries of the pin, proxsuite and
# cmeel-* wheels of the build environment (pyproject.toml pins the same pin for running).
cmake_minimum_required(VERSION 3.18...3.31)
project(cobot_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# No ISA flag (-march=native and the like): Eigen's layouts must match the ones the wheels'
# libraries were built with.

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# The wheels' cmeel prefixes on this interpreter's path: Pinocchio, ProxSuite, Eigen, coal, Boost, ...
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE cmeel_prefixes
  OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
string(REPLACE ":" ";" cmeel_prefixes "${cmeel_prefixes}")
list(PREPEND CMAKE_PREFIX_PATH ${cmeel_prefixes})
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT
  OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)

find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio 4.1 CONFIG REQUIRED)
find_package(proxsuite CONFIG REQUIRED COMPONENTS proxsuite)

# cobot_core: the algorithms, a static library a C++ program links (examples/period.cpp) as well
# as the Python module.
add_library(
  cobot_core STATIC
  core/controller.cpp
  core/follower.cpp
  core/geometry.cpp
  core/kinematics.cpp
  core/layout.cpp
  core/live_loop.cpp
  core/qp.cpp
  core/run.cpp
  core/terms/collision.cpp
  core/terms/human.cpp
  core/terms/joint_limits.cpp
  core/terms/manipulability.cpp
  core/terms/relaxation.cpp
  core/terms/singularity.cpp
  core/terms/ssm.cpp
  core/terms/tracking.cpp
  core/trajectory.cpp)
target_include_directories(cobot_core PUBLIC core)
find_package(Threads REQUIRED)
target_link_libraries(cobot_core PUBLIC pinocchio::pinocchio_default pinocchio::pinocchio_parsers proxsuite::proxsuite
                                        coal::coal Threads::Threads)
target_compile_options(cobot_core PRIVATE -Wall -Wextra)
set_target_properties(cobot_core PROPERTIES POSITION_INDEPENDENT_CODE ON)

# cobot_plant: the MuJoCo plant (core/plant/), against the headers and library the mujoco wheel
# ships (pyproject.toml pins the same version for running: the plant reads MuJoCo's structs).
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import mujoco, pathlib; print(pathlib.Path(mujoco.__file__).parent)"
  OUTPUT_VARIABLE mujoco_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
file(GLOB mujoco_library "${mujoco_dir}/libmujoco.so.*")
add_library(cobot_plant STATIC core/plant/mujoco_plant.cpp)
target_include_directories(cobot_plant SYSTEM PUBLIC "${mujoco_dir}/include")
target_link_libraries(cobot_plant PUBLIC cobot_core ${mujoco_library})
target_compile_options(cobot_plant PRIVATE -Wall -Wextra)
set_target_properties(cobot_plant PROPERTIES POSITION_INDEPENDENT_CODE ON)

# The Python module: one binding file per domain.
nanobind_add_module(
  _core
  NB_STATIC
  NOMINSIZE
  core/python/module.cpp
  core/python/robot.cpp
  core/python/trajectory.cpp
  core/python/parameters.cpp
  core/python/controller.cpp
  core/python/live_loop.cpp
  core/python/plant.cpp
  core/python/testing.cpp
  core/python/bench.cpp)
target_link_libraries(_core PRIVATE cobot_core cobot_plant)
target_compile_options(_core PRIVATE -Wall -Wextra)
# solver/_core*.so finds the wheels' libraries in site-packages/cmeel.prefix/lib and site-packages/mujoco.
set_target_properties(_core PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib;$ORIGIN/../mujoco")

# The C++ example: one period of a scenario, as a robot's real-time controller would run it
# (tests/test_core_example.py builds it in the editable build's tree and runs it).
add_executable(period_example EXCLUDE_FROM_ALL examples/period.cpp)
target_link_libraries(period_example PRIVATE cobot_core)

install(TARGETS _core LIBRARY DESTINATION solver)
