// Keeping away from singularities by maximising the manipulability index (docs/method.md §6),
// as solver/terms/manipulability.py.
#pragma once

#include <Eigen/Eigenvalues>

#include "human.hpp"

namespace cobot {

struct ManipulabilityParameters {
  double alpha = 0.0;  // weight α (0 turns it off)
  int order = 1;       // 1: first-order prediction of m; 2: add the convexified Hessian term
  Approach approach = Approach::linear;
  bool analytic = true;  // exact ∇m from ∂J/∂q, or the papers' central differences
};

// The part of −α T² H_m that keeps Q − α T² H_m positive semi-definite: eigenvalues of
// Q − α T² H_m below zero are clipped to zero. Writes the cost Hessian to add to Q into
// ``added`` and returns how many eigenvalues were clipped.
int convex_second_order(const ColumnMatrix& H_m, double alpha, double dt, double q_weight,
                        Eigen::SelfAdjointEigenSolver<ColumnMatrix>& eigen, ColumnMatrix& added);

// Linear approach: cost −α T ∇mᵀ qd (− ½ α T² qdᵀ H_m qd at second order).
// Quadratic approach: slack δ_m = m + T ∇mᵀ qd with cost ½ α (δ_m − m_max)².
class Manipulability : public Term {
 public:
  explicit Manipulability(int nv);

  ManipulabilityParameters values;

  void reserve(const Period& period, Layout& layout) const override;
  Rows prepare(TermContext& context, const Period& period) override;
  bool block(TermContext& context, const Period& period, QpBlock& block) override;

 private:
  bool active(const Period& period) const;
  Vector gradient_;
  ColumnMatrix hessian_, added_;
  Eigen::SelfAdjointEigenSolver<ColumnMatrix> eigen_;
};

}  // namespace cobot
