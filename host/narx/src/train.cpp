// Levenberg-Marquardt training of the host NARX, open loop then closed loop (narx_train.hpp).
#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <ostream>
#include <stdexcept>
#include <thread>

#include <fmt/format.h>

#include "lancio/host/narx_train.hpp"

namespace lancio::narx {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct View {
  Eigen::Map<const RowMat> w1, w2;
  Eigen::Map<const VectorXd> b1, b2;
};
View view(const NarxNet& n) {
  const model::NarxLayout l = n.layout();
  const double* p = n.parameters().data();
  return {{p + l.w1, l.hidden, l.regressors}, {p + l.w2, 3, l.hidden}, {p + l.b1, l.hidden}, {p + l.b2, 3}};
}

int thread_count(int requested) {
  if (requested > 0) return requested;
  const unsigned h = std::thread::hardware_concurrency();
  return h == 0 ? 1 : static_cast<int>(h);
}

// Runs f(part, begin, end) for the kTrainParts contiguous parts of [0, n) on `threads` threads (each part on
// one thread, taken in turn). Callers reduce the parts' results in part order, so nothing depends on threads.
template <typename F>
void for_parts(std::size_t n, int threads, F&& f) {
  constexpr auto parts = static_cast<std::size_t>(kTrainParts);
  std::atomic<std::size_t> next{0};
  auto work = [&] {
    for (std::size_t p = next.fetch_add(1); p < parts; p = next.fetch_add(1))
      f(p, n * p / parts, n * (p + 1) / parts);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::min(threads, kTrainParts); ++t) pool.emplace_back(work);
  work();
  for (auto& th : pool) th.join();
}

// ---- open-loop problem ----
struct OpenProblem {
  RowMat X;  // samples x R (normalised regressors)
  RowMat Y;  // samples x 3 (normalised targets)
};
OpenProblem open_problem(const NarxNet& net, const std::vector<dataset::Trial>& trials,
                         std::size_t max_samples) {
  std::size_t total = 0;
  for (const auto& t : trials) total += t.steps.size() > 1 ? t.steps.size() - 1 : 0;
  const std::size_t stride =
      max_samples > 0 && total > max_samples ? (total + max_samples - 1) / max_samples : 1;
  OpenProblem p;
  p.X.resize(static_cast<Eigen::Index>((total + stride - 1) / stride), net.regressors());
  p.Y.resize(p.X.rows(), 3);
  Eigen::Index row = 0;
  std::size_t global = 0;
  VectorXd r(net.regressors());
  for (const auto& t : trials) {
    if (t.steps.size() < 2) continue;
    DelayLines lines(net, rest_state(net, t.steps[0].palm));
    for (std::size_t k = 0; k + 1 < t.steps.size(); ++k, ++global) {
      lines.push_command(t.steps[k].command);
      const Eigen::Vector3d next = net.normalise_palm(t.steps[k + 1].palm);
      if (global % stride == 0) {
        lines.regressor(r);
        p.X.row(row) = r.transpose();
        p.Y.row(row) = next.transpose();
        ++row;
      }
      lines.push_output(next);  // series-parallel: the measured output feeds the next regressor
    }
  }
  p.X.conservativeResize(row, Eigen::NoChange);
  p.Y.conservativeResize(row, Eigen::NoChange);
  return p;
}

double open_sse(const NarxNet& net, const OpenProblem& p, int threads) {
  std::array<double, kTrainParts> part{};
  const View w = view(net);
  for_parts(static_cast<std::size_t>(p.X.rows()), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    constexpr std::size_t kChunk = 512;
    double s = 0;
    for (std::size_t c = b; c < e; c += kChunk) {
      const auto n = static_cast<Eigen::Index>(std::min(kChunk, e - c));
      const auto ci = static_cast<Eigen::Index>(c);
      MatrixXd a = (w.w1 * p.X.middleRows(ci, n).transpose()).colwise() + w.b1;
      a = a.array().tanh().matrix();
      MatrixXd y = (w.w2 * a).colwise() + w.b2;
      s += (y - p.Y.middleRows(ci, n).transpose()).squaredNorm();
    }
    part[t] = s;
  });
  double s = 0;
  for (double v : part) s += v;
  return s;
}

// Normal equations of a least-squares problem: JtJ (lower triangle valid), Jte, sse.
struct Normal {
  MatrixXd jtj;
  VectorXd jte;
  double sse = 0;
  void zero(int np) {
    jtj.setZero(np, np);
    jte.setZero(np);
    sse = 0;
  }
  void add(const Normal& o) {
    jtj += o.jtj;
    jte += o.jte;
    sse += o.sse;
  }
};

// The open-loop normal equations without the Jacobian. A sample's row for output o is
//   [ W2[o,h] d_h x~ for every h | e_o (x) a | e_o ]   (W1 and b1 | W2 | b2),
// with a = tanh(W1 r + b1), d = 1 - a.^2 and x~ = [r; 1]. So the W1/b1 block of J^T J is
//   J^T J[(h,i),(k,j)] = C[h,k] sum_s d_h d_k x~_i x~_j,   C = W2^T W2,
// whose distinct sums are one product Dv^T Xv, where a sample's row of Dv holds d_h d_k (h <= k) and its row
// of Xv x~_i x~_j (i <= j): H(H+1)/2 x Ra(Ra+1)/2 multiply-adds per sample instead of the 3 P^2 / 2 of
// rank-updating the Jacobian's rows (about 5x fewer at hidden 32, 3 delays). The W2 and b2 rows are zero but
// for their output, so the rest is small blocks, and W2[o,h] factors out of the cross terms.
struct OpenNormalAccumulator {
  int H = 0, Ra = 0;
  std::vector<std::array<int, 2>> dpairs, xpairs;  // (h <= k), (i <= j)
  MatrixXd ddxx;                                   // sum d_h d_k x~_i x~_j: dpairs x xpairs
  MatrixXd dx_a;                                   // sum d_h x~_i a_k: (h*Ra + i) x k
  VectorXd dx_1;                                   // sum d_h x~_i: (h*Ra + i)
  MatrixXd a_a;                                    // sum a_h a_k
  VectorXd a_1;                                    // sum a_h
  MatrixXd jte_w1;                                 // H x Ra
  MatrixXd jte_w2;                                 // 3 x H
  Eigen::Vector3d jte_b2 = Eigen::Vector3d::Zero();
  double samples = 0, sse = 0;

  explicit OpenNormalAccumulator(int hidden, int regressors) : H(hidden), Ra(regressors + 1) {
    for (int h = 0; h < H; ++h)
      for (int k = h; k < H; ++k) dpairs.push_back({h, k});
    for (int i = 0; i < Ra; ++i)
      for (int j = i; j < Ra; ++j) xpairs.push_back({i, j});
    ddxx.setZero(static_cast<Eigen::Index>(dpairs.size()), static_cast<Eigen::Index>(xpairs.size()));
    dx_a.setZero(H * Ra, H);
    dx_1.setZero(H * Ra);
    a_a.setZero(H, H);
    a_1.setZero(H);
    jte_w1.setZero(H, Ra);
    jte_w2.setZero(3, H);
  }
  void add(const OpenNormalAccumulator& o) {
    ddxx += o.ddxx;
    dx_a += o.dx_a;
    dx_1 += o.dx_1;
    a_a += o.a_a;
    a_1 += o.a_1;
    jte_w1 += o.jte_w1;
    jte_w2 += o.jte_w2;
    jte_b2 += o.jte_b2;
    samples += o.samples;
    sse += o.sse;
  }

  // Adds a block of samples (rows of X and Y).
  void accumulate(const View& w, const Eigen::Ref<const RowMat>& X, const Eigen::Ref<const RowMat>& Y) {
    const Eigen::Index n = X.rows(), R = Ra - 1;
    xa_.resize(n, Ra);
    xa_.leftCols(R) = X;
    xa_.col(R).setOnes();
    act_.noalias() = X * w.w1.transpose();  // n x H
    act_.rowwise() += w.b1.transpose();
    act_ = act_.array().tanh().matrix();
    err_.noalias() = act_ * w.w2.transpose();  // n x 3
    err_.rowwise() += w.b2.transpose();
    err_ -= Y;
    d_ = (1.0 - act_.array().square()).matrix();
    dv_.resize(n, static_cast<Eigen::Index>(dpairs.size()));
    for (std::size_t c = 0; c < dpairs.size(); ++c)
      dv_.col(static_cast<Eigen::Index>(c)) = d_.col(dpairs[c][0]).cwiseProduct(d_.col(dpairs[c][1]));
    xv_.resize(n, static_cast<Eigen::Index>(xpairs.size()));
    for (std::size_t c = 0; c < xpairs.size(); ++c)
      xv_.col(static_cast<Eigen::Index>(c)) = xa_.col(xpairs[c][0]).cwiseProduct(xa_.col(xpairs[c][1]));
    ddxx.noalias() += dv_.transpose() * xv_;
    dx_.resize(n, H * Ra);
    for (int h = 0; h < H; ++h) dx_.middleCols(h * Ra, Ra) = xa_.array().colwise() * d_.col(h).array();
    dx_a.noalias() += dx_.transpose() * act_;
    dx_1 += dx_.colwise().sum().transpose();
    a_a.noalias() += act_.transpose() * act_;
    a_1 += act_.colwise().sum().transpose();
    // J^T e: W1/b1 (h,i): sum_s d_h (sum_o e_o W2[o,h]) x~_i; W2 (o,h): sum_s e_o a_h; b2: sum_s e_o.
    const MatrixXd q = d_.cwiseProduct(err_ * w.w2);  // n x H
    jte_w1.noalias() += q.transpose() * xa_;
    jte_w2.noalias() += err_.transpose() * act_;
    jte_b2 += err_.colwise().sum().transpose();
    samples += static_cast<double>(n);
    sse += err_.squaredNorm();
  }

  // The normal equations in the parameter layout (model.hpp: W1 row-major, b1, W2 row-major, b2), J^T J
  // whole.
  void expand(const View& w, const model::NarxLayout& l, Normal& out) const {
    const int R = Ra - 1;
    const auto np = static_cast<Eigen::Index>(l.count);
    out.jtj.setZero(np, np);
    out.jte.setZero(np);
    auto w1 = [&](int h, int i) -> Eigen::Index {
      return i < R ? static_cast<Eigen::Index>(l.w1) + h * R + i : static_cast<Eigen::Index>(l.b1) + h;
    };
    auto w2 = [&](int o, int h) -> Eigen::Index { return static_cast<Eigen::Index>(l.w2) + o * H + h; };
    auto b2 = [&](int o) -> Eigen::Index { return static_cast<Eigen::Index>(l.b2) + o; };
    auto set = [&](Eigen::Index a, Eigen::Index b, double v) {
      out.jtj(a, b) = v;
      out.jtj(b, a) = v;
    };
    const MatrixXd c = w.w2.transpose() * w.w2;  // H x H
    for (std::size_t dc = 0; dc < dpairs.size(); ++dc) {
      const auto [h, k] = dpairs[dc];
      for (std::size_t xc = 0; xc < xpairs.size(); ++xc) {
        const auto [i, j] = xpairs[xc];
        const double v = c(h, k) * ddxx(static_cast<Eigen::Index>(dc), static_cast<Eigen::Index>(xc));
        set(w1(h, i), w1(k, j), v);
        set(w1(h, j), w1(k, i), v);
      }
    }
    for (int o = 0; o < 3; ++o) {
      for (int h = 0; h < H; ++h)
        for (int i = 0; i < Ra; ++i) {
          const double w2oh = w.w2(o, h);
          for (int k = 0; k < H; ++k) set(w1(h, i), w2(o, k), w2oh * dx_a(h * Ra + i, k));
          set(w1(h, i), b2(o), w2oh * dx_1[h * Ra + i]);
        }
      for (int h = 0; h < H; ++h) {
        for (int k = 0; k < H; ++k) set(w2(o, h), w2(o, k), a_a(h, k));
        set(w2(o, h), b2(o), a_1[h]);
        out.jte[w2(o, h)] = jte_w2(o, h);
      }
      set(b2(o), b2(o), samples);
      out.jte[b2(o)] = jte_b2[o];
    }
    for (int h = 0; h < H; ++h)
      for (int i = 0; i < Ra; ++i) out.jte[w1(h, i)] = jte_w1(h, i);
    out.sse = sse;
  }

 private:
  MatrixXd xa_, act_, err_, d_, dv_, xv_, dx_;
};

void open_normal(const NarxNet& net, const OpenProblem& p, int threads, Normal& out) {
  std::vector<OpenNormalAccumulator> parts(kTrainParts,
                                           OpenNormalAccumulator(net.hidden(), net.regressors()));
  const View w = view(net);
  for_parts(static_cast<std::size_t>(p.X.rows()), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    constexpr std::size_t kChunk = 256;  // samples per block: the GEMMs' inner dimension
    for (std::size_t c = b; c < e; c += kChunk) {
      const auto n = static_cast<Eigen::Index>(std::min(kChunk, e - c));
      const auto ci = static_cast<Eigen::Index>(c);
      parts[t].accumulate(w, p.X.middleRows(ci, n), p.Y.middleRows(ci, n));
    }
  });
  for (std::size_t t = 1; t < parts.size(); ++t) parts[0].add(parts[t]);
  parts[0].expand(w, net.layout(), out);
}

// ---- closed-loop problem: windows ----
struct Window {
  RolloutState start;  // physical units
  std::vector<Vec7> commands;
  std::vector<Eigen::Vector3d> targets;  // normalised y(s+1..s+L)
};
std::vector<Window> windows(const NarxNet& net, const std::vector<dataset::Trial>& trials, int horizon,
                            int stride) {
  std::vector<Window> out;
  const auto H = static_cast<std::size_t>(std::max(1, horizon));
  const auto S = static_cast<std::size_t>(std::max(1, stride));
  for (const auto& t : trials) {
    const std::size_t n = t.steps.size();
    Vec7 integral{};  // sum of the commands before step s
    std::size_t summed = 0;
    for (std::size_t s = 0; s + 1 < n; s += S) {
      const std::size_t L = std::min(H, n - 1 - s);
      if (L < 2 && s > 0) break;
      for (; summed < s; ++summed)
        for (int j = 0; j < 7; ++j) integral[j] += t.steps[summed].command[j] * net.dt_s();
      Window w;
      for (int i = 0; i < net.ny(); ++i) {
        const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(s) - i;
        w.start.y_history.push_back(t.steps[static_cast<std::size_t>(std::max<std::ptrdiff_t>(idx, 0))].palm);
      }
      for (int j = 1; j < net.nu(); ++j) {
        const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(s) - j;
        w.start.u_history.push_back(idx >= 0 ? t.steps[static_cast<std::size_t>(idx)].command : Vec7{});
      }
      w.start.command_integral = integral;
      for (std::size_t k = 0; k < L; ++k) {
        w.commands.push_back(t.steps[s + k].command);
        w.targets.push_back(net.normalise_palm(t.steps[s + k + 1].palm));
      }
      out.push_back(std::move(w));
    }
  }
  return out;
}

// The closed-loop normal equations. A step's Jacobian rows (3 x P) are the direct term (d y_n / d theta at
// the step's regressor) plus what the fed-back outputs carry, sum_i d y_n / d y(block i) * (rows of the
// output i steps back). The fed-back part is dense, so J^T J costs 3 P^2 / 2 multiply-adds per step: most of
// the closed loop's time. Rows are gathered across windows into blocks of kBlockRows; each block's product is
// taken in single precision (twice the speed of double on x86-64's baseline SSE2) and summed into J^T J in
// double. Everything else (the rows, J^T e, the SSE that decides whether a step is taken) stays double. The
// rounding, about 1e-7 of J^T J's largest entries, is small against the damping the closed loop runs with (mu
// 1e2-1e3 on the demo's data): there it changed the steps by about 1 % and the held-out error by less than 1
// % either way (docs/performance.md).
class ClosedNormalAccumulator {
 public:
  static constexpr Eigen::Index kBlockRows = 768;
  ClosedNormalAccumulator(const NarxNet& net, Normal& out, const Derivatives& d)
      : net_(net),
        w_(view(net)),
        l_(net.layout()),
        out_(out),
        d_(d),
        rows_(kBlockRows, net.parameter_count()),
        err_(kBlockRows) {
    out_.zero(net.parameter_count());
    sens_.assign(static_cast<std::size_t>(net.ny()), RowMat::Zero(3, net.parameter_count()));
    for (RowMat* m : {&cur_, &prev1_, &prev2_}) m->setZero(3, net.parameter_count());
  }

  void window(const Window& w) {
    const int ny = net_.ny(), H = net_.hidden(), R = net_.regressors();
    for (auto& s : sens_) s.setZero();
    Eigen::Vector3d e1 = Eigen::Vector3d::Zero(), e2 = Eigen::Vector3d::Zero();
    DelayLines lines(net_, w.start);
    VectorXd r(R);
    for (std::size_t k = 0; k < w.commands.size(); ++k) {
      lines.push_command(w.commands[k]);
      lines.regressor(r);
      const VectorXd a = (w_.w1 * r + w_.b1).array().tanh().matrix();
      const Eigen::Vector3d y = w_.w2 * a + w_.b2;
      const Eigen::Vector3d e = y - w.targets[k];
      const Eigen::Matrix<double, 3, Eigen::Dynamic> g =
          w_.w2 * (1.0 - a.array().square()).matrix().asDiagonal();
      RowMat& jd = cur_;
      // Direct term: g_o (x) r (W1), g_o (b1), a (W2 row o), 1 (b2[o]).
      jd.setZero();
      for (int o = 0; o < 3; ++o) {
        for (int h = 0; h < H; ++h)
          jd.row(o).segment(static_cast<Eigen::Index>(l_.w1) + h * R, R) = g(o, h) * r.transpose();
        jd.row(o).segment(static_cast<Eigen::Index>(l_.b1), H) = g.row(o);
        jd.row(o).segment(static_cast<Eigen::Index>(l_.w2) + o * H, H) = a.transpose();
        jd(o, static_cast<Eigen::Index>(l_.b2) + o) = 1.0;
      }
      // Output feedback: d y_n / d (regressor block i) = g W1[:, 3i..3i+2] times the rows of y_n(k - i).
      if (ny > 0) {
        const Eigen::Matrix<double, 3, Eigen::Dynamic> jr = g * w_.w1.leftCols(3 * ny);
        for (int i = 0; i < ny; ++i)
          jd.noalias() += jr.middleCols(3 * i, 3) * sens_[static_cast<std::size_t>(i)];
        std::rotate(sens_.rbegin(), sens_.rbegin() + 1, sens_.rend());  // the oldest becomes the newest slot
        sens_[0] = jd;
      }
      push(jd, e);
      // The step's first and second differences against the measured palm's (Derivatives).
      if (k >= 1 && d_.velocity > 0) push(d_.velocity * (jd - prev1_), d_.velocity * (e - e1));
      if (k >= 2 && d_.acceleration > 0)
        push(d_.acceleration * (jd - 2 * prev1_ + prev2_), d_.acceleration * (e - 2 * e1 + e2));
      std::swap(prev2_, prev1_);
      prev1_ = jd;
      e2 = e1;
      e1 = e;
      lines.push_output(y);
    }
  }

  // Three residuals and their Jacobian rows into the block.
  template <typename J>
  void push(const J& rows, const Eigen::Vector3d& e) {
    rows_.middleRows(fill_, 3) = rows;
    err_.segment<3>(fill_) = e;
    out_.sse += e.squaredNorm();
    fill_ += 3;
    if (fill_ + 3 > kBlockRows) flush();
  }

  // Adds the rows gathered so far (call once more after the last window).
  void flush() {
    if (fill_ == 0) return;
    const auto block = rows_.topRows(fill_);
    rows_f_ = block.cast<float>();
    jtj_f_.setZero(out_.jtj.rows(), out_.jtj.cols());
    jtj_f_.selfadjointView<Eigen::Lower>().rankUpdate(rows_f_.transpose());
    out_.jtj.triangularView<Eigen::Lower>() += jtj_f_.cast<double>();
    out_.jte.noalias() += block.transpose() * err_.head(fill_);
    fill_ = 0;
  }

 private:
  const NarxNet& net_;
  View w_;
  model::NarxLayout l_;
  Normal& out_;
  Derivatives d_;
  RowMat cur_, prev1_, prev2_;  // this step's Jacobian rows and the two before
  RowMat rows_;
  VectorXd err_;
  Eigen::Index fill_ = 0;
  std::vector<RowMat> sens_;  // d y_n(k - i) / d theta, 3 x P, newest first
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows_f_;
  Eigen::MatrixXf jtj_f_;
};

// The squared error of one window's closed-loop run.
double window_sse(const NarxNet& net, const Window& w, const Derivatives& d) {
  DelayLines lines(net, w.start);
  VectorXd r(net.regressors());
  double sse = 0;
  Eigen::Vector3d e1 = Eigen::Vector3d::Zero(), e2 = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < w.commands.size(); ++k) {
    lines.push_command(w.commands[k]);
    lines.regressor(r);
    const Eigen::Vector3d y = net.forward(r);
    const Eigen::Vector3d e = y - w.targets[k];
    sse += e.squaredNorm();
    if (k >= 1 && d.velocity > 0) sse += d.velocity * d.velocity * (e - e1).squaredNorm();
    if (k >= 2 && d.acceleration > 0)
      sse += d.acceleration * d.acceleration * (e - 2 * e1 + e2).squaredNorm();
    e2 = e1;
    e1 = e;
    lines.push_output(y);
  }
  return sse;
}

double closed_sse(const NarxNet& net, const std::vector<Window>& ws, int threads, const Derivatives& d) {
  std::array<double, kTrainParts> part{};
  for_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    double s = 0;
    for (std::size_t i = b; i < e; ++i) s += window_sse(net, ws[i], d);
    part[t] = s;
  });
  double s = 0;
  for (double v : part) s += v;
  return s;
}

void closed_normal(const NarxNet& net, const std::vector<Window>& ws, int threads, Normal& out,
                   const Derivatives& d) {
  std::vector<Normal> parts(kTrainParts);
  for_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    ClosedNormalAccumulator acc(net, parts[t], d);
    for (std::size_t i = b; i < e; ++i) acc.window(ws[i]);
    acc.flush();
  });
  out.zero(net.parameter_count());
  for (const auto& nm : parts) out.add(nm);
}

std::size_t window_values(const std::vector<Window>& ws) {
  std::size_t n = 0;
  for (const auto& w : ws) n += 3 * w.commands.size();
  return n;
}

std::string eta_text(double seconds) {
  const auto s = static_cast<long>(std::lround(std::max(0.0, seconds)));
  return fmt::format("{}:{:02d}", s / 60, s % 60);
}

// Generic LM loop. normal(net, Normal&) computes JtJ/Jte/SSE at net; sse(net) the training SSE; val(net) the
// validation SSE per value (or NaN for none).
struct LmResult {
  int epochs = 0;
  double train_mse = 0, val_mse = std::numeric_limits<double>::quiet_NaN();
  std::string stop;
};
template <typename NormalF, typename SseF, typename ValF>
LmResult levenberg_marquardt(NarxNet& net, const TrainOptions& o, int max_epochs, std::size_t values,
                             const char* phase, NormalF&& normal, SseF&& sse, ValF&& val) {
  LmResult res;
  double mu = o.mu;
  NarxNet best = net;
  double best_val = val(net);
  double cur_train = std::numeric_limits<double>::quiet_NaN();
  int fails = 0;
  const auto t0 = std::chrono::steady_clock::now();
  Normal nm;
  res.stop = "max epochs";
  const double denom = static_cast<double>(std::max<std::size_t>(values, 1));
  for (int epoch = 1; epoch <= max_epochs; ++epoch) {
    normal(net, nm);
    cur_train = nm.sse;
    if (!std::isfinite(nm.sse)) {
      res.stop = "non-finite error";
      break;
    }
    if (nm.sse / denom <= o.goal) {
      res.stop = "goal reached";
      break;
    }
    const MatrixXd jtj = nm.jtj.selfadjointView<Eigen::Lower>();
    bool accepted = false;
    while (mu <= o.mu_max) {
      MatrixXd a = jtj;
      a.diagonal().array() += mu;
      Eigen::LLT<MatrixXd> llt(a);
      if (llt.info() == Eigen::Success) {
        const VectorXd delta = llt.solve(nm.jte);
        NarxNet trial = net;
        trial.parameters() -= delta;
        const double s = sse(trial);
        if (std::isfinite(s) && s < nm.sse) {
          net = std::move(trial);
          cur_train = s;
          mu = std::max(mu * o.mu_dec, 1e-20);
          accepted = true;
          break;
        }
      }
      mu *= o.mu_inc;
    }
    res.epochs = epoch;
    if (!accepted) {
      res.stop = "mu exceeded mu_max";
      break;
    }
    const double v = val(net);
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (o.progress)
      *o.progress << fmt::format("{} epoch {}/{}: train mse {:.4g}{} mu {:.1e} ({:.2f} s/epoch, ETA {})\n",
                                 phase, epoch, max_epochs, cur_train / denom,
                                 std::isnan(v) ? std::string() : fmt::format(" val mse {:.4g}", v), mu,
                                 elapsed / epoch, eta_text(elapsed / epoch * (max_epochs - epoch)))
                  << std::flush;
    if (std::isnan(v)) {
      best = net;
    } else if (v < best_val || std::isnan(best_val)) {
      best_val = v;
      best = net;
      fails = 0;
    } else if (++fails >= o.patience) {
      res.stop = fmt::format("validation failed {} times", fails);
      break;
    }
  }
  net = std::move(best);
  res.train_mse = sse(net) / denom;
  res.val_mse = best_val;
  return res;
}

}  // namespace

NormalEquations open_loop_normal_equations(const NarxNet& net, const std::vector<dataset::Trial>& trials,
                                           int threads) {
  const OpenProblem p = open_problem(net, trials, 0);
  Normal nm;
  open_normal(net, p, thread_count(threads), nm);
  return {std::move(nm.jtj), std::move(nm.jte), nm.sse};
}

NormalEquations closed_loop_normal_equations(const NarxNet& net, const std::vector<dataset::Trial>& trials,
                                             int horizon, int stride, int threads, const Derivatives& d) {
  Normal nm;
  closed_normal(net, windows(net, trials, horizon, stride), thread_count(threads), nm, d);
  return {nm.jtj.selfadjointView<Eigen::Lower>(), std::move(nm.jte), nm.sse};
}

double open_loop_mse(const NarxNet& net, const std::vector<dataset::Trial>& trials) {
  const OpenProblem p = open_problem(net, trials, 0);
  if (p.X.rows() == 0) return 0;
  return open_sse(net, p, 1) / (3.0 * static_cast<double>(p.X.rows()));
}

NarxNet train_narx(const std::vector<dataset::Trial>& all, const TrainOptions& o, TrainReport* report) {
  const auto t0 = std::chrono::steady_clock::now();
  const int threads = thread_count(o.threads);
  std::vector<dataset::Trial> train = all, val;
  if (o.val_ratio > 0 && all.size() >= 3) {
    dataset::Split s = dataset::split(all, 1.0 - o.val_ratio, o.seed ^ 0x5eedULL);
    train = std::move(s.train);
    val = std::move(s.test);
  }
  if (train.empty()) throw std::invalid_argument("train_narx: no training trials");
  NarxNet net = o.init ? *o.init : NarxNet(o.hidden, o.ny, o.nu, o.command_integral, o.dt_s);
  if (!o.init) {
    net.set_normalisation(train);
    net.initialise(o.seed);
  }
  TrainReport rep;

  // 1. open loop.
  {
    const OpenProblem p = open_problem(net, train, o.max_samples);
    const OpenProblem pv = open_problem(net, val, o.max_samples);
    if (o.progress)
      *o.progress << fmt::format(
          "open loop: {} training samples ({} trials), {} validation samples ({} trials), {} "
          "weights, {} thread(s)\n",
          p.X.rows(), train.size(), pv.X.rows(), val.size(), net.parameter_count(), threads);
    const LmResult r = levenberg_marquardt(
        net, o, o.epochs, static_cast<std::size_t>(3 * p.X.rows()), "open loop",
        [&](const NarxNet& n, Normal& nm) { open_normal(n, p, threads, nm); },
        [&](const NarxNet& n) { return open_sse(n, p, threads); },
        [&](const NarxNet& n) {
          return pv.X.rows() == 0 ? std::numeric_limits<double>::quiet_NaN()
                                  : open_sse(n, pv, threads) / (3.0 * static_cast<double>(pv.X.rows()));
        });
    rep.open_epochs = r.epochs;
    rep.open_train_mse = r.train_mse;
    rep.open_val_mse = r.val_mse;
    rep.stop_reason_open = r.stop;
  }
  // 2. closed loop.
  if (o.cl_epochs > 0) {
    const auto ws = windows(net, train, o.cl_horizon, o.cl_stride);
    const auto wv = windows(net, val, o.cl_horizon, o.cl_stride);
    const std::size_t nvals = window_values(ws), nvv = window_values(wv);
    if (o.progress)
      *o.progress << fmt::format("closed loop: {} training windows of <= {} steps, {} validation windows\n",
                                 ws.size(), o.cl_horizon, wv.size());
    const LmResult r = levenberg_marquardt(
        net, o, o.cl_epochs, nvals, "closed loop",
        [&](const NarxNet& n, Normal& nm) { closed_normal(n, ws, threads, nm, o.derivatives); },
        [&](const NarxNet& n) { return closed_sse(n, ws, threads, o.derivatives); },
        [&](const NarxNet& n) {
          return nvv == 0 ? std::numeric_limits<double>::quiet_NaN()
                          : closed_sse(n, wv, threads, o.derivatives) / static_cast<double>(nvv);
        });
    rep.closed_epochs = r.epochs;
    rep.closed_train_mse = r.train_mse;
    rep.closed_val_mse = r.val_mse;
    rep.stop_reason_closed = r.stop;
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return net;
}

}  // namespace lancio::narx
