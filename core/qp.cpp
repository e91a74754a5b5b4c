// The only translation unit with ProxQP's templates.
#include "qp.hpp"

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
    l_.resize(C_.rows());
  }
  residual_.resize(std::max(A_.rows(), C_.rows()));
}

void QpProblem::start(int size, int equalities, int inequalities) {
  // Room for the padding too: ProxQP's row capacity is a multiple of the chunk that only grows.
  reserve(size, equalities, (inequalities + QpSolver::kRowChunk - 1) / QpSolver::kRowChunk * QpSolver::kRowChunk);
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

void QpProblem::pad(int capacity) {
  if (capacity > C_.rows()) throw std::logic_error("ProxQP's row capacity exceeds the problem's buffers");
  C_.block(inequalities_, 0, capacity - inequalities_, size_).setZero();
  u_.segment(inequalities_, capacity - inequalities_).setConstant(kInfinity);
  l_.head(capacity).setConstant(-kInfinity);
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

  bool solved() const { return qp->results.info.status == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED; }
};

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
  const int size = problem.size(), equalities = problem.equalities(), inequalities = problem.inequalities();
  const bool warm = s.warm && s.size == size && s.equalities == equalities && inequalities <= s.capacity;
  const int capacity = warm ? s.capacity : (inequalities + kRowChunk - 1) / kRowChunk * kRowChunk;
  problem.pad(capacity);
  const auto run = [&](bool first) {
    const auto H = problem.H();
    const auto A = problem.A();
    const auto C = problem.C_padded(capacity);
    if (first)
      s.qp->init(H, problem.g(), A, problem.b(), C, problem.l_padded(capacity), problem.u_padded(capacity),
                 problem.lower(), problem.upper());
    else
      s.qp->update(H, problem.g(), A, problem.b(), C, problem.l_padded(capacity), problem.u_padded(capacity),
                   problem.lower(), problem.upper());
    s.qp->solve();
  };
  if (warm) {
    run(false);
    if (s.solved()) {
      z.head(size) = s.qp->results.x;
      return true;
    }
  }
  // The KKT system with its active rows, chosen outright (solver/qp.py's QpSolver.solve says why).
  s.qp.emplace(size, equalities, capacity, true, proxsuite::proxqp::HessianType::Dense,
               proxsuite::proxqp::DenseBackend::PrimalDualLDLT);
  s.qp->settings.eps_abs = s.eps_abs;
  s.qp->settings.eps_rel = 0.0;
  s.qp->settings.max_iter = s.max_iter;
  // ProxQP's default infeasibility test (1e-4) declares feasible QPs with a stiff slack weight
  // and a narrow slack box infeasible after a few iterations; at this tolerance only a truly
  // infeasible QP stops it early.
  s.qp->settings.eps_primal_inf = kInfeasibilityTolerance;
  s.qp->settings.eps_dual_inf = kInfeasibilityTolerance;
  s.qp->settings.initial_guess = proxsuite::proxqp::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  run(true);
  if (!s.solved()) {
    s.warm = false;
    return false;
  }
  s.warm = true;
  s.size = size;
  s.equalities = equalities;
  s.capacity = capacity;
  z.head(size) = s.qp->results.x;
  return true;
}

}  // namespace cobot
