// The only translation unit with ProxQP's templates.
#include "qp.hpp"

#include <algorithm>
#include <limits>
#include <optional>
#include <proxsuite/proxqp/dense/dense.hpp>

namespace cobot {

Layout::Layout(int nv) : nv_(nv), size_(nv) {
  spans_[static_cast<int>(Column::qd)] = {0, nv};
  present_[static_cast<int>(Column::qd)] = true;
}

Span Layout::add(Column column, int size) {
  const int i = static_cast<int>(column);
  spans_[i] = {size_, size};
  present_[i] = true;
  size_ += size;
  return spans_[i];
}

Span Layout::operator[](Column column) const {
  const int i = static_cast<int>(column);
  if (!present_[i]) throw std::logic_error("a term wrote to a column it did not reserve");
  return spans_[i];
}

void QpProblem::reserve(int size, int equalities, int inequalities) {
  const bool wider = size > H_.rows();
  if (wider) {
    H_.resize(size, size);
    g_.resize(size);
    lower_.resize(size);
    upper_.resize(size);
  }
  if (wider || equalities > A_.rows()) {
    A_.resize(std::max<Eigen::Index>(equalities, A_.rows()), H_.cols());
    b_.resize(A_.rows());
  }
  if (wider || inequalities > C_.rows()) {
    C_.resize(std::max<Eigen::Index>(inequalities, C_.rows()), H_.cols());
    u_.resize(C_.rows());
  }
  residual_.resize(std::max(A_.rows(), C_.rows()));
}

void QpProblem::start(int size, int equalities, int inequalities) {
  reserve(size, equalities, inequalities);
  size_ = size;
  equalities_ = equalities;
  inequalities_ = inequalities;
  H().setZero();
  g().setZero();
  A().setZero();
  b().setZero();
  C().setZero();
  u().setZero();
  lower().setConstant(-kInfinity);
  upper().setConstant(kInfinity);
}

bool QpProblem::finite() const {
  return H().allFinite() && g().allFinite() && A().allFinite() && b().allFinite() && C().allFinite() && u().allFinite();
}

double QpProblem::violation(const Eigen::Ref<const Vector>& z) {
  double worst = 0.0;
  worst = py_max(worst, (lower() - z).maxCoeff());
  worst = py_max(worst, (z - upper()).maxCoeff());
  if (equalities_) {
    auto residual = residual_.head(equalities_);
    residual.noalias() = A() * z;
    worst = py_max(worst, (residual - b()).cwiseAbs().maxCoeff());
  }
  if (inequalities_) {
    auto residual = residual_.head(inequalities_);
    residual.noalias() = C() * z;
    worst = py_max(worst, (residual - u()).maxCoeff());
  }
  return worst;
}

QpBlock::QpBlock(QpProblem& problem, const Layout& layout, int equality_row, int equalities, int inequality_row,
                 int inequalities, Info& info)
    : info(info),
      problem_(problem),
      layout_(layout),
      equality_row_(equality_row),
      equalities_(equalities),
      inequality_row_(inequality_row),
      inequalities_(inequalities) {}

void QpBlock::H(Column column, double weight) {
  const Span s = layout_[column];
  problem_.H().block(s.start, s.start, s.size, s.size).diagonal().array() += weight;
}

void QpBlock::g(Column column, double value) {
  const Span s = layout_[column];
  problem_.g().segment(s.start, s.size).array() += value;
}

void QpBlock::A(Column column, double value) { A(column).diagonal().array() += value; }

void QpBlock::C(Column column, double value) { C(column).diagonal().array() += value; }

void QpBlock::lower(Column column, double bound) {
  const Span s = layout_[column];
  auto bounds = problem_.lower().segment(s.start, s.size);
  for (int k = 0; k < s.size; ++k) bounds[k] = np_max(bounds[k], bound);
}

void QpBlock::lower(Column column, const Eigen::Ref<const Vector>& bound) {
  const Span s = layout_[column];
  auto bounds = problem_.lower().segment(s.start, s.size);
  for (int k = 0; k < s.size; ++k) bounds[k] = np_max(bounds[k], bound[k]);
}

void QpBlock::upper(Column column, double bound) {
  const Span s = layout_[column];
  auto bounds = problem_.upper().segment(s.start, s.size);
  for (int k = 0; k < s.size; ++k) bounds[k] = np_min(bounds[k], bound);
}

void QpBlock::upper(Column column, const Eigen::Ref<const Vector>& bound) {
  const Span s = layout_[column];
  auto bounds = problem_.upper().segment(s.start, s.size);
  for (int k = 0; k < s.size; ++k) bounds[k] = np_min(bounds[k], bound[k]);
}

namespace dense = proxsuite::proxqp::dense;

struct QpSolver::Impl {
  double eps_abs;
  int max_iter;
  std::optional<dense::QP<double>> qp;
  // (size, equalities, capacity) of the problem ProxQP holds; unset after a failure.
  bool warm = false;
  int size = 0, equalities = 0, capacity = 0;
  // The rows handed to ProxQP (the problem's rows ``rows``, then empty ones up to the
  // capacity), and the screening's scratch; all only grow.
  Matrix C;
  Vector u, l, norms, tightness;
  Vector scaled;  // H's diagonal (at least kDiagonalFloor) when ProxQP last equilibrated the problem
  Eigen::VectorXi rows, order;

  bool solved() const { return qp->results.info.status == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED; }
  int screen(const QpProblem& problem);
  bool solve(QpProblem& problem, int count, Vector& z);
};

namespace {

template <class Buffer>
void grow(Buffer& buffer, Eigen::Index rows) {
  if (buffer.rows() < rows) buffer.resize(rows);
}

}  // namespace

// solver/qp.py's screened_rows: the kept rows' indices in ``rows``, in order; returns their count.
int QpSolver::Impl::screen(const QpProblem& problem) {
  const int m = problem.inequalities();
  const auto C = problem.C();
  const auto u = problem.u();
  grow(norms, m);
  grow(tightness, m);
  grow(order, m);
  grow(rows, m);
  for (int i = 0; i < m; ++i) {
    norms[i] = C.row(i).norm();
    tightness[i] = norms[i] > 0.0 ? u[i] / norms[i] : -std::numeric_limits<double>::infinity();
    order[i] = i;
  }
  // Tightest first, ties in row order (numpy's stable argsort), without a stable sort's buffer.
  std::sort(order.data(), order.data() + m,
            [&](int a, int b) { return tightness[a] < tightness[b] || (tightness[a] == tightness[b] && a < b); });
  int count = 0;
  for (int k = 0; k < m; ++k) {
    const int i = order[k];
    bool keep = true;
    if (norms[i] > 0.0)
      for (int t = 0; t < count && keep; ++t) {
        const int j = rows[t];
        keep = norms[j] == 0.0 || C.row(i).dot(C.row(j)) / (norms[i] * norms[j]) <= kScreenCosine;
      }
    if (keep) rows[count++] = i;
  }
  std::sort(rows.data(), rows.data() + count);
  return count;
}

// ProxQP on ``problem`` with only its inequality rows ``rows.head(count)``.
bool QpSolver::Impl::solve(QpProblem& problem, int count, Vector& z) {
  const int size = problem.size(), equalities = problem.equalities();
  const bool resume = warm && this->size == size && this->equalities == equalities && count <= capacity;
  const int rows_now = resume ? capacity : (count + kRowChunk - 1) / kRowChunk * kRowChunk;
  if (C.rows() < rows_now || C.cols() < size)
    C.resize(std::max<Eigen::Index>(rows_now, C.rows()), std::max<Eigen::Index>(size, C.cols()));
  grow(u, rows_now);
  grow(l, rows_now);
  auto C_in = C.topLeftCorner(rows_now, size);
  for (int k = 0; k < count; ++k) {
    C_in.row(k) = problem.C().row(rows[k]);
    u[k] = problem.u()[rows[k]];
  }
  C_in.bottomRows(rows_now - count).setZero();
  u.segment(count, rows_now - count).setConstant(kInfinity);
  l.head(rows_now).setConstant(-kInfinity);
  const auto run = [&](bool first) {
    if (first) {
      qp->init(problem.H(), problem.g(), problem.A(), problem.b(), C_in, l.head(rows_now), u.head(rows_now),
               problem.lower(), problem.upper());
      grow(scaled, size);
      for (int i = 0; i < size; ++i) scaled[i] = std::max(problem.H().diagonal()[i], kDiagonalFloor);
    } else {
      // ProxQP's equilibration, kept from the cold start, again once a cost weight has moved
      // by kScaleDrift since (solver/qp.py's QpSolver._solve says why).
      bool refresh = false;
      const auto diagonal = problem.H().diagonal();
      for (int i = 0; i < size && !refresh; ++i) {
        const double ratio = std::max(diagonal[i], kDiagonalFloor) / scaled[i];
        refresh = ratio > kScaleDrift || ratio < 1.0 / kScaleDrift;
      }
      if (refresh)
        for (int i = 0; i < size; ++i) scaled[i] = std::max(diagonal[i], kDiagonalFloor);
      qp->update(problem.H(), problem.g(), problem.A(), problem.b(), C_in, l.head(rows_now), u.head(rows_now),
                 problem.lower(), problem.upper(), refresh);
    }
    qp->solve();
  };
  if (resume) {
    run(false);
    if (solved()) {
      z.head(size) = qp->results.x;
      return true;
    }
  }
  // The KKT system with its active rows, chosen outright (solver/qp.py's QpSolver._solve says why).
  qp.emplace(size, equalities, rows_now, true, proxsuite::proxqp::HessianType::Dense,
             proxsuite::proxqp::DenseBackend::PrimalDualLDLT);
  qp->settings.eps_abs = eps_abs;
  qp->settings.eps_rel = 0.0;
  qp->settings.max_iter = max_iter;
  // ProxQP's default infeasibility test (1e-4) declares feasible QPs with a stiff slack weight
  // and a narrow slack box infeasible after a few iterations; at this tolerance only a truly
  // infeasible QP stops it early.
  qp->settings.eps_primal_inf = kInfeasibilityTolerance;
  qp->settings.eps_dual_inf = kInfeasibilityTolerance;
  qp->settings.initial_guess = proxsuite::proxqp::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  run(true);
  if (!solved()) {
    warm = false;
    return false;
  }
  warm = true;
  this->size = size;
  this->equalities = equalities;
  capacity = rows_now;
  z.head(size) = qp->results.x;
  return true;
}

QpSolver::QpSolver(double eps_abs, int max_iter) : impl_(std::make_unique<Impl>()) {
  impl_->eps_abs = eps_abs;
  impl_->max_iter = max_iter;
}

QpSolver::~QpSolver() = default;

bool QpSolver::solve(QpProblem& problem, Vector& z) {
  if (fault.kind != SolverFault::Kind::none && fault.calls != 0) {
    if (fault.calls > 0) --fault.calls;
    if (fault.kind == SolverFault::Kind::fail) return false;
    z.head(problem.size()).setConstant(fault.value);
    return true;
  }
  Impl& s = *impl_;
  const int m = problem.inequalities();
  const int count = s.screen(problem);
  if (!s.solve(problem, count, z)) return false;
  if (count == m) return true;
  // The rows left out, each against the solution: within ProxQP's own tolerance, it is the minimiser.
  const auto x = z.head(problem.size());
  bool violated = false;
  for (int i = 0, k = 0; i < m && !violated; ++i) {
    if (k < count && s.rows[k] == i) {
      ++k;
      continue;
    }
    violated = problem.C().row(i).dot(x) - problem.u()[i] > s.eps_abs;
  }
  if (!violated) return true;
  for (int i = 0; i < m; ++i) s.rows[i] = i;
  return s.solve(problem, m, z);
}

}  // namespace cobot
