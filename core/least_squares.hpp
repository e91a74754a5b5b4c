// numpy.linalg.lstsq's solution of least norm, J⁺ rhs with the singular values at most
// rcond·σ_max dropped: the one solver relaxation's return and speed and separation monitoring
// share (docs/method.md §5.1, §10).
#pragma once

#include <Eigen/SVD>

#include "common.hpp"

namespace cobot {

class LeastSquares {
 public:
  // For J of ``rows`` × ``cols``; ``rcond`` as numpy's (numpy's default: ε·max(rows, cols)).
  LeastSquares(int rows, int cols, double rcond)
      : svd_(rows, cols, Eigen::ComputeThinU | Eigen::ComputeThinV), coefficients_(Vector::Zero(std::min(rows, cols))) {
    svd_.setThreshold(rcond);
  }

  // x = J⁺ rhs; J must be finite (numpy's lstsq raises where the SVD does not converge).
  template <class Rhs>
  void solve(const ColumnMatrix& J, const Eigen::MatrixBase<Rhs>& rhs, Vector& x) {
    svd_.compute(J);
    const auto& singular = svd_.singularValues();
    coefficients_.noalias() = svd_.matrixU().transpose() * rhs;
    for (Eigen::Index i = 0; i < singular.size(); ++i)
      coefficients_[i] = singular[i] > svd_.threshold() * singular[0] ? coefficients_[i] / singular[i] : 0.0;
    x.noalias() = svd_.matrixV() * coefficients_;
  }

 private:
  Eigen::JacobiSVD<ColumnMatrix> svd_;
  Vector coefficients_;
};

}  // namespace cobot
