// Levenberg-Marquardt training of the host NARX, open loop then closed loop (narx_train.hpp).
#include <Eigen/Cholesky>
#include <algorithm>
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
    for (std::size_t p = next.fetch_add(1); p < parts; p = next.fetch_add(1)) f(p, n * p / parts, n * (p + 1) / parts);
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
OpenProblem open_problem(const NarxNet& net, const std::vector<dataset::Trial>& trials, std::size_t max_samples) {
  std::size_t total = 0;
  for (const auto& t : trials) total += t.steps.size() > 1 ? t.steps.size() - 1 : 0;
  const std::size_t stride = max_samples > 0 && total > max_samples ? (total + max_samples - 1) / max_samples : 1;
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

// Rows of d y_n / d theta for a block of samples, written into jc (3n x P), residuals into ec.
void jacobian_block(const NarxNet& net, const View& w, const Eigen::Ref<const RowMat>& X,
                    const Eigen::Ref<const RowMat>& Y, MatrixXd& jc, VectorXd& ec) {
  const int H = net.hidden(), R = net.regressors();
  const model::NarxLayout l = net.layout();
  const auto n = X.rows();
  jc.setZero(3 * n, net.parameter_count());
  ec.resize(3 * n);
  MatrixXd a = (w.w1 * X.transpose()).colwise() + w.b1;  // H x n
  a = a.array().tanh().matrix();
  const MatrixXd y = (w.w2 * a).colwise() + w.b2;  // 3 x n
  for (Eigen::Index s = 0; s < n; ++s) {
    const VectorXd d = (1.0 - a.col(s).array().square()).matrix();  // tanh'
    for (int o = 0; o < 3; ++o) {
      const Eigen::Index row = 3 * s + o;
      ec[row] = y(o, s) - Y(s, o);
      for (int h = 0; h < H; ++h) {
        const double g = w.w2(o, h) * d[h];
        jc.block(row, static_cast<Eigen::Index>(l.w1) + h * R, 1, R) = g * X.row(s);
        jc(row, static_cast<Eigen::Index>(l.b1) + h) = g;
        jc(row, static_cast<Eigen::Index>(l.w2) + o * H + h) = a(h, s);
      }
      jc(row, static_cast<Eigen::Index>(l.b2) + o) = 1.0;
    }
  }
}

void open_normal(const NarxNet& net, const OpenProblem& p, int threads, Normal& out) {
  const int np = net.parameter_count();
  std::vector<Normal> parts(kTrainParts);
  const View w = view(net);
  for_parts(static_cast<std::size_t>(p.X.rows()), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    Normal& nm = parts[t];
    nm.zero(np);
    constexpr std::size_t kChunk = 128;  // 384 rows of the Jacobian at a time
    MatrixXd jc;
    VectorXd ec;
    for (std::size_t c = b; c < e; c += kChunk) {
      const auto n = static_cast<Eigen::Index>(std::min(kChunk, e - c));
      const auto ci = static_cast<Eigen::Index>(c);
      jacobian_block(net, w, p.X.middleRows(ci, n), p.Y.middleRows(ci, n), jc, ec);
      nm.jtj.selfadjointView<Eigen::Lower>().rankUpdate(jc.transpose());
      nm.jte.noalias() += jc.transpose() * ec;
      nm.sse += ec.squaredNorm();
    }
  });
  out.zero(np);
  for (const auto& nm : parts) out.add(nm);
}

// ---- closed-loop problem: windows ----
struct Window {
  RolloutState start;  // physical units
  std::vector<Vec7> commands;
  std::vector<Eigen::Vector3d> targets;  // normalised y(s+1..s+L)
};
std::vector<Window> windows(const NarxNet& net, const std::vector<dataset::Trial>& trials, int horizon, int stride) {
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

// Closed-loop sensitivities of one window: appends rows/residuals to the normal equations (or only the SSE).
void window_normal(const NarxNet& net, const Window& w, Normal* nm, double& sse) {
  const int np = net.parameter_count(), ny = net.ny(), R = net.regressors();
  const std::size_t K = w.commands.size();
  DelayLines lines(net, w.start);
  std::vector<MatrixXd> sens;  // d yline[i] / d theta, 3 x P, newest first
  if (nm) sens.assign(static_cast<std::size_t>(ny), MatrixXd::Zero(3, np));
  VectorXd r(R);
  MatrixXd jd(3, np);
  constexpr std::size_t kChunkRows = 384;
  MatrixXd jc(nm ? static_cast<Eigen::Index>(kChunkRows) : 0, np);
  VectorXd ec(nm ? static_cast<Eigen::Index>(kChunkRows) : 0);
  Eigen::Index fill = 0;
  auto flush = [&] {
    if (!nm || fill == 0) return;
    nm->jtj.selfadjointView<Eigen::Lower>().rankUpdate(jc.topRows(fill).transpose());
    nm->jte.noalias() += jc.topRows(fill).transpose() * ec.head(fill);
    fill = 0;
  };
  for (std::size_t k = 0; k < K; ++k) {
    lines.push_command(w.commands[k]);
    lines.regressor(r);
    const Eigen::Vector3d y = net.forward(r);
    const Eigen::Vector3d e = y - w.targets[k];
    sse += e.squaredNorm();
    if (nm) {
      net.jacobian_params(r, jd);
      const MatrixXd jr = net.jacobian_regressor(r);
      for (int i = 0; i < ny; ++i) jd.noalias() += jr.block(0, 3 * i, 3, 3) * sens[static_cast<std::size_t>(i)];
      for (int i = ny - 1; i > 0; --i) std::swap(sens[static_cast<std::size_t>(i)], sens[static_cast<std::size_t>(i - 1)]);
      if (ny > 0) sens[0] = jd;
      jc.middleRows(fill, 3) = jd;
      ec.segment<3>(fill) = e;
      fill += 3;
      if (fill + 3 > static_cast<Eigen::Index>(kChunkRows)) flush();
    }
    lines.push_output(y);
  }
  flush();
}

double closed_sse(const NarxNet& net, const std::vector<Window>& ws, int threads) {
  std::array<double, kTrainParts> part{};
  for_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    double s = 0;
    for (std::size_t i = b; i < e; ++i) window_normal(net, ws[i], nullptr, s);
    part[t] = s;
  });
  double s = 0;
  for (double v : part) s += v;
  return s;
}

void closed_normal(const NarxNet& net, const std::vector<Window>& ws, int threads, Normal& out) {
  const int np = net.parameter_count();
  std::vector<Normal> parts(kTrainParts);
  for_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
    Normal& nm = parts[t];
    nm.zero(np);
    for (std::size_t i = b; i < e; ++i) window_normal(net, ws[i], &nm, nm.sse);
  });
  out.zero(np);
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
      *o.progress << fmt::format("{} epoch {}/{}: train mse {:.4g}{} mu {:.1e} ({:.2f} s/epoch, ETA {})\n", phase,
                                 epoch, max_epochs, cur_train / denom,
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
      *o.progress << fmt::format("open loop: {} training samples ({} trials), {} validation samples ({} trials), {} "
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
      *o.progress << fmt::format("closed loop: {} training windows of <= {} steps, {} validation windows\n", ws.size(),
                                 o.cl_horizon, wv.size());
    const LmResult r = levenberg_marquardt(
        net, o, o.cl_epochs, nvals, "closed loop",
        [&](const NarxNet& n, Normal& nm) { closed_normal(n, ws, threads, nm); },
        [&](const NarxNet& n) { return closed_sse(n, ws, threads); },
        [&](const NarxNet& n) {
          return nvv == 0 ? std::numeric_limits<double>::quiet_NaN()
                          : closed_sse(n, wv, threads) / static_cast<double>(nvv);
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
