// numpy.linalg.lstsq's solution of least norm, J⁺ rhs with the singular values at most
// rcond·σ_max dropped: the one solver relaxation's return and speed and separation monitoring
// share (docs/method.md §5.1, §10), as solver/least_squares.py computes it. A J of full row rank,
// well conditioned, has it in closed form from the Cholesky factor of J Jᵀ, x = Jᵀ (J Jᵀ)⁻¹ rhs,
// at about a thirtieth of an SVD's cost, kept where its residual shows it accurate; elsewhere
// the SVD decides the rank.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/SVD>

#include "common.hpp"

namespace cobot {

class LeastSquares {
 public:
  // solver/least_squares.py's RESIDUAL: the closed form is kept where ‖J x − rhs‖ ≤ kResidual·‖rhs‖.
  static constexpr double kResidual = 1e-10;

  // For J of ``rows`` × ``cols``; ``rcond`` as numpy's (numpy's default: ε·max(rows, cols)).
  LeastSquares(int rows, int cols, double rcond)
      : svd_(rows, cols, Eigen::ComputeThinU | Eigen::ComputeThinV),
        gram_(ColumnMatrix::Zero(rows, rows)),
        llt_(rows),
        y_(Vector::Zero(rows)),
        residual_(Vector::Zero(rows)),
        coefficients_(Vector::Zero(std::min(rows, cols))),
        closed_form_(rows <= cols) {
    svd_.setThreshold(rcond);
  }

  // x = J⁺ rhs; J must be finite (numpy's lstsq raises where the SVD does not converge).
  template <class Rhs>
  void solve(const ColumnMatrix& J, const Eigen::MatrixBase<Rhs>& rhs, Vector& x) {
    if (closed_form_) {
      gram_.noalias() = J * J.transpose();
      llt_.compute(gram_);
      if (llt_.info() == Eigen::Success) {
        y_ = rhs;
        llt_.solveInPlace(y_);
        x.noalias() = J.transpose() * y_;
        residual_.noalias() = J * x;
        residual_ -= rhs;
        if (residual_.norm() <= kResidual * rhs.norm()) return;
      }
    }
    svd_.compute(J);
    const auto& singular = svd_.singularValues();
    coefficients_.noalias() = svd_.matrixU().transpose() * rhs;
    for (Eigen::Index i = 0; i < singular.size(); ++i)
      coefficients_[i] = singular[i] > svd_.threshold() * singular[0] ? coefficients_[i] / singular[i] : 0.0;
    x.noalias() = svd_.matrixV() * coefficients_;
  }

 private:
  Eigen::JacobiSVD<ColumnMatrix> svd_;
  ColumnMatrix gram_;
  Eigen::LLT<ColumnMatrix> llt_;
  Vector y_, residual_, coefficients_;
  bool closed_form_;
};

}  // namespace cobot
