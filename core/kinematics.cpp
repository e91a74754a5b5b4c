// The only translation unit with Pinocchio's algorithms (they take most of the build time).
#include "kinematics.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/parsers/urdf.hpp>
#include <pinocchio/spatial/explog.hpp>
#include <sstream>

namespace cobot {

namespace {

constexpr auto kLocalWorldAligned = pinocchio::LOCAL_WORLD_ALIGNED;

std::string joined(const std::vector<std::string>& names) {
  std::ostringstream out;
  for (size_t i = 0; i < names.size(); ++i) out << (i ? ", " : "") << names[i];
  return out.str();
}

// m = sqrt(det(J Jᵀ)), the original work's formula (solver/kinematics.py's manipulability).
double determinant_manipulability(const Matrix6xd& J) {
  const Eigen::Matrix<double, 6, 6> gram = J * J.transpose();
  return std::sqrt(py_max(gram.determinant(), 0.0));
}

}  // namespace

struct Robot::Model {
  pinocchio::Model model;
  std::vector<pinocchio::FrameIndex> ee_ids;
};

Robot::Robot(const RobotDescription& description) : model_(std::make_unique<Model>()), description_(description) {
  pinocchio::Model full;
  try {
    pinocchio::urdf::buildModel(description.urdf_path, full);
  } catch (const std::exception& error) {
    throw InvalidInput("cannot read the URDF " + description.urdf_path + ": " + error.what());
  }
  std::vector<std::string> unknown;
  for (const auto& joint : description.joints)
    if (!full.existJointName(joint)) unknown.push_back(joint);
  require(unknown.empty(), "unknown joints [" + joined(unknown) + "]");
  std::vector<pinocchio::JointIndex> locked;
  for (size_t j = 1; j < full.names.size(); ++j)
    if (std::find(description.joints.begin(), description.joints.end(), full.names[j]) == description.joints.end())
      locked.push_back(full.getJointId(full.names[j]));
  pinocchio::Model& model = model_->model;
  pinocchio::buildReducedModel(full, locked, pinocchio::neutral(full), model);
  const std::vector<std::string> names(model.names.begin() + 1, model.names.end());
  require(names == description.joints,
          "joints [" + joined(description.joints) + "] are not in kinematic order [" + joined(names) + "]");
  require(model.nq == model.nv, "only joints with one coordinate per velocity are supported");
  nv_ = model.nv;
  require(!description.ee_frames.empty(), "no end-effector frame");
  for (const auto& frame : description.ee_frames) {
    require(model.existFrame(frame), "unknown end-effector frame '" + frame + "'");
    model_->ee_ids.push_back(model.getFrameId(frame));
  }
  const auto check_vector = [&](const Vector& v, const char* name) {
    require(v.size() == nv_ && v.allFinite(),
            std::string(name) + " must hold " + std::to_string(nv_) + " finite values");
  };
  check_vector(description.q_min, "q_min");
  check_vector(description.q_max, "q_max");
  check_vector(description.v_max, "v_max");
  check_vector(description.a_max, "a_max");
  require(std::isfinite(description.m_max) && description.m_max > 0, "m_max must be positive and finite");
  const auto bodies = description.capsule_radii.size();
  require(bodies > 0, "no collision capsule");
  require(description.capsule_joints.size() == bodies && description.capsule_a.cols() == bodies &&
              description.capsule_b.cols() == bodies,
          "capsule joints, ends and radii must have one entry per capsule");
  require(description.capsule_a.allFinite() && description.capsule_b.allFinite() &&
              description.capsule_radii.allFinite() && (description.capsule_radii.array() >= 0).all(),
          "capsule ends and radii must be finite, radii non-negative");
  for (Eigen::Index b = 0; b < bodies; ++b)
    require(description.capsule_joints[b] > 0 && description.capsule_joints[b] < model.njoints,
            "capsule joint index out of range");
  supports_ = ColumnMatrix::Zero(model.njoints, nv_);
  for (pinocchio::JointIndex j = 1; j < static_cast<pinocchio::JointIndex>(model.njoints); ++j)
    for (size_t k = 1; k < model.supports[j].size(); ++k)
      supports_(j, model.joints[model.supports[j][k]].idx_v()) = 1.0;
}

Robot::~Robot() = default;

struct Kinematics::Data {
  explicit Data(const pinocchio::Model& model)
      : data(model),
        scratch(model),
        frame_J(6, model.nv),
        gram_llt(6),
        shifted(model.nv),
        plus(model.nv),
        minus(model.nv),
        Y(6, model.nv) {}
  pinocchio::Data data;     // at the period's configuration
  pinocchio::Data scratch;  // for other configurations (the numeric derivatives)
  Matrix6xd frame_J;
  Eigen::LLT<Eigen::Matrix<double, 6, 6>> gram_llt;
  Vector shifted, plus, minus;
  Matrix6xd Y;
};

Kinematics::Kinematics(std::shared_ptr<const Robot> robot)
    : robot_(std::move(robot)), data_(std::make_unique<Data>(robot_->model_->model)) {}

Kinematics::~Kinematics() = default;

namespace {

// J⁺ᵀ = (J Jᵀ)⁻¹ J and m = sqrt(det(J Jᵀ)) from one Cholesky factorisation of J Jᵀ
// (solver/kinematics.py's _gram_solve): m is the product of the factor's diagonal.
bool gram_solve(const Matrix6xd& J, Eigen::LLT<Eigen::Matrix<double, 6, 6>>& llt, double& m, Matrix6xd& Y) {
  llt.compute(J * J.transpose());
  if (llt.info() != Eigen::Success) {
    m = 0.0;
    return false;
  }
  m = llt.matrixLLT().diagonal().prod();
  Y = llt.solve(J);
  return true;
}

// ∂m/∂q_i = m · trace(J⁺ ∂J/∂q_i) from J alone (solver/kinematics.py's manipulability_gradient,
// docs/method.md §6): with column J_j = [v_j; ω_j] and Y = J⁺ᵀ the trace is
//     ω_i · Σ_{j ≥ i} (v_j × y_v,j + ω_j × y_ω,j) + v_i · Σ_{j < i} (y_v,j × ω_j),
// both sums running totals over the columns: O(n) where the kinematic Hessian is O(n²).
template <class Jacobian, class Pseudoinverse>
void gradient_from_jacobian(const Eigen::MatrixBase<Jacobian>& J, const Eigen::MatrixBase<Pseudoinverse>& Y, double m,
                            Vector& gradient) {
  const auto n = J.cols();
  Vector3 ahead = Vector3::Zero();
  for (Eigen::Index i = n - 1; i >= 0; --i) {
    ahead += J.col(i).template head<3>().cross(Y.col(i).template head<3>()) +
             J.col(i).template tail<3>().cross(Y.col(i).template tail<3>());
    gradient[i] = J.col(i).template tail<3>().dot(ahead);
  }
  Vector3 behind = Vector3::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    gradient[i] = m * (gradient[i] + J.col(i).template head<3>().dot(behind));
    behind += Y.col(i).template head<3>().cross(J.col(i).template tail<3>());
  }
}

}  // namespace

void Kinematics::compute(const Vector& q, KinematicState& state) {
  const pinocchio::Model& model = robot_->model_->model;
  pinocchio::Data& data = data_->data;
  const RobotDescription& description = robot_->description_;
  state.q = q;
  pinocchio::computeJointJacobians(model, data, q);
  const auto& ee_ids = robot_->model_->ee_ids;
  for (size_t k = 0; k < ee_ids.size(); ++k) {
    const auto& pose = pinocchio::updateFramePlacement(model, data, ee_ids[k]);
    state.ee_position.col(k) = pose.translation();
    state.ee_rotation.middleCols<3>(3 * k) = pose.rotation();
    data_->frame_J.setZero();
    pinocchio::getFrameJacobian(model, data, ee_ids[k], kLocalWorldAligned, data_->frame_J);
    state.J.middleRows<6>(6 * k) = data_->frame_J;
  }
  state.J_world = data.J;
  for (Eigen::Index b = 0; b < description.capsule_radii.size(); ++b) {
    const auto& placement = data.oMi[description.capsule_joints[b]];
    state.capsule_a.col(b) = placement.rotation() * description.capsule_a.col(b) + placement.translation();
    state.capsule_b.col(b) = placement.rotation() * description.capsule_b.col(b) + placement.translation();
  }
  data_->frame_J = state.J.topRows<6>();
  state.gram_ok = gram_solve(data_->frame_J, data_->gram_llt, state.m, data_->Y);
  if (state.gram_ok) state.Y = data_->Y;
}

void Kinematics::manipulability_gradient(const KinematicState& state, Vector& gradient) {
  gradient.setZero();
  if (!state.gram_ok || state.m < 1e-12) return;
  gradient_from_jacobian(state.J_first(), state.Y, state.m, gradient);
}

double Kinematics::manipulability_at(const Vector& q) {
  const pinocchio::Model& model = robot_->model_->model;
  data_->frame_J.setZero();
  pinocchio::computeFrameJacobian(model, data_->scratch, q, robot_->model_->ee_ids[0], kLocalWorldAligned,
                                  data_->frame_J);
  return determinant_manipulability(data_->frame_J);
}

void Kinematics::gradient_at(const Vector& q, Vector& gradient) {
  const pinocchio::Model& model = robot_->model_->model;
  pinocchio::Data& scratch = data_->scratch;
  gradient.setZero();
  pinocchio::computeJointJacobians(model, scratch, q);
  data_->frame_J.setZero();
  pinocchio::getFrameJacobian(model, scratch, robot_->model_->ee_ids[0], kLocalWorldAligned, data_->frame_J);
  double m = 0.0;
  if (!gram_solve(data_->frame_J, data_->gram_llt, m, data_->Y) || m < 1e-12) return;
  gradient_from_jacobian(data_->frame_J, data_->Y, m, gradient);
}

void Kinematics::numeric_manipulability_gradient(const Vector& q, Vector& gradient) {
  constexpr double h = 1e-6;
  Vector& shifted = data_->shifted;
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    shifted = q;
    shifted[i] += h;
    const double up = manipulability_at(shifted);
    shifted[i] = q[i] - h;
    gradient[i] = (up - manipulability_at(shifted)) / (2 * h);
  }
}

void Kinematics::manipulability_hessian(const Vector& q, bool analytic, ColumnMatrix& hessian) {
  constexpr double h = 1e-5;
  const auto n = q.size();
  Vector& shifted = data_->shifted;
  if (analytic) {
    for (Eigen::Index i = 0; i < n; ++i) {  // row i: ∂∇m/∂q_i
      shifted = q;
      shifted[i] += h;
      gradient_at(shifted, data_->plus);
      shifted[i] = q[i] - h;
      gradient_at(shifted, data_->minus);
      hessian.row(i) = ((data_->plus - data_->minus) / (2 * h)).transpose();
    }
  } else {
    for (Eigen::Index i = 0; i < n; ++i)
      for (Eigen::Index j = 0; j < n; ++j) {
        const auto m = [&](double si, double sj) {
          shifted = q;
          shifted[i] += si * h;
          shifted[j] += sj * h;
          return manipulability_at(shifted);
        };
        hessian(i, j) = (m(1, 1) - m(1, -1) - m(-1, 1) + m(-1, -1)) / (4 * h * h);
      }
  }
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = i; j < n; ++j) hessian(i, j) = hessian(j, i) = (hessian(i, j) + hessian(j, i)) / 2;
}

Vector3 log3(const Matrix3& R) { return pinocchio::log3(R); }

}  // namespace cobot
