// The QP of one period: the variable layout, the terms' blocks, their stacking and ProxQP
// (docs/method.md §2, §12), as solver/qp.py does it.
//
//     minimize ½ Zᵀ H Z + gᵀ Z  s.t.  A Z = b,  C Z ≤ u,  Z⁻ ≤ Z ≤ Z⁺
//
// Z = [qd; slacks]; only Layout knows where each column lives. The stacked matrices are
// buffers sized once (they grow only when a period needs more rows than any before), used as
// their top-left blocks.
#pragma once

#include <array>
#include <memory>

#include "common.hpp"
#include "geometry.hpp"

namespace cobot {

// The named columns of Z, in the order the terms reserve them.
enum class Column { qd = 0, relaxation, manipulability, gaze };

struct Span {
  int start = 0;
  int size = 0;
};

// Where each column of Z lives: joint velocities first, then the slacks the terms ask for.
class Layout {
 public:
  explicit Layout(int nv);
  // Reserves ``size`` slack columns under ``column``.
  Span add(Column column, int size);
  Span operator[](Column column) const;
  bool contains(Column column) const { return present_[static_cast<int>(column)]; }
  int size() const { return size_; }
  int nv() const { return nv_; }

 private:
  std::array<Span, 4> spans_{};
  std::array<bool, 4> present_{};
  int nv_;
  int size_;
};

// How many equality and inequality rows a term adds this period.
struct Rows {
  int equalities = 0;
  int inequalities = 0;
};

struct Separation;

// What the terms measured this period, for results and the app (solver/qp.py's QpBlock.info).
struct Info {
  const Pairs* pairs = nullptr;            // set by the obstacle term when it ran
  const Separation* separation = nullptr;  // set by speed and separation monitoring when it ran
  bool has_gaze = false;
  Vector3 gaze_point = Vector3::Zero();
  double gaze_distance = 0.0;
  int hessian_clipped = -1;  // eigenvalues clipped by the second-order term; -1 when it did not run

  void clear() { *this = Info(); }
};

// Every block stacked: equality rows in term order, then inequality rows, then the cost and the box.
class QpProblem {
 public:
  // Grows the buffers to hold a problem of these dimensions (allocates only when they grow).
  void reserve(int size, int equalities, int inequalities);
  // Zero cost and rows, absent bounds, for a problem of these dimensions (within the reserve).
  void start(int size, int equalities, int inequalities);

  int size() const { return size_; }
  int equalities() const { return equalities_; }
  int inequalities() const { return inequalities_; }

  auto H() { return H_.topLeftCorner(size_, size_); }
  auto g() { return g_.head(size_); }
  auto A() { return A_.topLeftCorner(equalities_, size_); }
  auto b() { return b_.head(equalities_); }
  auto C() { return C_.topLeftCorner(inequalities_, size_); }
  auto u() { return u_.head(inequalities_); }
  auto lower() { return lower_.head(size_); }
  auto upper() { return upper_.head(size_); }
  auto H() const { return H_.topLeftCorner(size_, size_); }
  auto g() const { return g_.head(size_); }
  auto A() const { return A_.topLeftCorner(equalities_, size_); }
  auto b() const { return b_.head(equalities_); }
  auto C() const { return C_.topLeftCorner(inequalities_, size_); }
  auto u() const { return u_.head(inequalities_); }
  auto lower() const { return lower_.head(size_); }
  auto upper() const { return upper_.head(size_); }

  // Whether the cost and every constraint row are finite (a NaN joint makes them NaN).
  bool finite() const;
  // Largest violation of any constraint by ``z`` (0 when feasible).
  double violation(const Eigen::Ref<const Vector>& z);

 private:
  Matrix H_, A_, C_;
  Vector g_, b_, u_, lower_, upper_, residual_;
  int size_ = 0;
  int equalities_ = 0;
  int inequalities_ = 0;
};

// What one term adds to the QP, written in place on its own rows (solver/qp.py's QpBlock).
// A piece is a matrix on the named columns, or a number standing for that times the identity.
class QpBlock {
 public:
  QpBlock(QpProblem& problem, const Layout& layout, int equality_row, int equalities, int inequality_row,
          int inequalities, Info& info);

  const Layout& layout() const { return layout_; }

  // Cost pieces on the diagonal blocks.
  void H(Column column, double weight);
  template <class Piece>
  void H(Column column, const Eigen::MatrixBase<Piece>& piece) {
    const Span s = layout_[column];
    problem_.H().block(s.start, s.start, s.size, s.size) += piece;
  }
  void g(Column column, double value);
  template <class Piece>
  void g(Column column, const Eigen::MatrixBase<Piece>& piece) {
    const Span s = layout_[column];
    problem_.g().segment(s.start, s.size) += piece;
  }

  // This block's equality rows A Z = b on ``column``'s columns.
  auto A(Column column) {
    const Span s = layout_[column];
    return problem_.A().block(equality_row_, s.start, equalities_, s.size);
  }
  void A(Column column, double value);
  auto b() { return problem_.b().segment(equality_row_, equalities_); }

  // This block's inequality rows C Z ≤ u.
  auto C(Column column) {
    const Span s = layout_[column];
    return problem_.C().block(inequality_row_, s.start, inequalities_, s.size);
  }
  void C(Column column, double value);
  auto u() { return problem_.u().segment(inequality_row_, inequalities_); }

  // Box bounds on Z: the largest lower and the smallest upper bound of all blocks hold.
  void lower(Column column, double bound);
  void lower(Column column, const Eigen::Ref<const Vector>& bound);
  void upper(Column column, double bound);
  void upper(Column column, const Eigen::Ref<const Vector>& bound);

  Info& info;

 private:
  QpProblem& problem_;
  const Layout& layout_;
  int equality_row_, equalities_, inequality_row_, inequalities_;
};

// A fault the tests inject into the solver (as monkeypatching solver/qp.py's QpSolver.solve
// does on the Python path): the next ``calls`` solves (all of them while negative) report a
// failure or return ``value`` everywhere, without running ProxQP.
struct SolverFault {
  enum class Kind { none, fail, value };
  Kind kind = Kind::none;
  double value = 0.0;
  long calls = -1;
};

// Dense ProxQP, warm started from the previous period while the dimensions hold. The
// inequality rows are padded with empty ones up to a capacity that only grows, in chunks of
// kRowChunk, so that obstacle pairs coming and going do not force a cold start. ProxQP first
// sees the screened rows only (solver/qp.py's screened_rows): tightest first, a row within
// kScreenCosine in direction of one already taken is left out, and every row goes back in when
// the solution violates one left out. A warm start equilibrates the problem again when a cost
// weight on H's diagonal has moved by more than kScaleDrift since ProxQP last did.
class QpSolver {
 public:
  static constexpr int kRowChunk = 4;
  static constexpr double kInfeasibilityTolerance = 1e-12;  // ProxQP's eps_primal_inf and eps_dual_inf
  static constexpr double kScreenCosine = 0.999;
  static constexpr double kScaleDrift = 10.0;      // a cost weight moved this much: equilibrate again
  static constexpr double kDiagonalFloor = 1e-12;  // H's zero diagonal entries count as this

  QpSolver(double eps_abs = 1e-9, int max_iter = 200);
  ~QpSolver();
  QpSolver(const QpSolver&) = delete;
  QpSolver& operator=(const QpSolver&) = delete;

  // The minimiser in ``z``, or false when ProxQP does not report it solved. Solves with the
  // screened rows, then with every row when a row left out is violated by more than eps_abs.
  // Warm starts from the previous period; when that does not converge, solves again from a
  // cold start.
  bool solve(QpProblem& problem, Vector& z);

  SolverFault fault;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cobot
