#include "lancio/host/narx.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>
#include <ostream>
#include <random>
#include <stdexcept>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace lancio::narx {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * uniform01(rng); }

// Views of theta in the model layout.
struct View {
  Eigen::Map<const RowMat> w1, w2;
  Eigen::Map<const VectorXd> b1, b2;
};
View view(const NarxNet& n) {
  const model::NarxLayout l = model::narx_layout(n.hidden(), n.ny(), n.nu());
  const double* p = n.parameters().data();
  return {{p + l.w1, l.hidden, l.regressors}, {p + l.w2, 3, l.hidden}, {p + l.b1, l.hidden}, {p + l.b2, 3}};
}

// Normalised data of one trial.
struct TrialData {
  std::vector<Eigen::Vector3d> y;               // normalised palm per step
  std::vector<Eigen::Matrix<double, robot::kArmJoints, 1>> u;  // normalised command per step
};
TrialData normalised(const NarxNet& net, const dataset::Trial& t) {
  TrialData d;
  d.y.reserve(t.steps.size());
  d.u.reserve(t.steps.size());
  for (const auto& s : t.steps) {
    d.y.push_back(net.normalise_palm(s.palm));
    d.u.push_back(net.normalise_command(s.command));
  }
  return d;
}

// Regressor predicting y(k+1) from measured data; rest history before step 0.
void fill_regressor(const NarxNet& net, const TrialData& d, std::size_t k,
                    const Eigen::Matrix<double, robot::kArmJoints, 1>& u_rest_n, Eigen::Ref<VectorXd> r) {
  int p = 0;
  for (int i = 0; i < net.ny(); ++i) {
    const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(k) - i;
    r.segment<3>(p) = d.y[static_cast<std::size_t>(std::max<std::ptrdiff_t>(idx, 0))];
    p += 3;
  }
  for (int j = 0; j < net.nu(); ++j) {
    const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(k) - j;
    r.segment<robot::kArmJoints>(p) = idx >= 0 ? d.u[static_cast<std::size_t>(idx)] : u_rest_n;
    p += 7;
  }
}

int thread_count(int requested) {
  if (requested > 0) return requested;
  const unsigned h = std::thread::hardware_concurrency();
  return h == 0 ? 1 : static_cast<int>(h);
}

// Runs f(part, begin, end) over `threads` contiguous partitions of [0, n), in parallel.
template <typename F>
void parallel_parts(std::size_t n, int threads, F&& f) {
  const auto t = static_cast<std::size_t>(std::max(1, threads));
  std::vector<std::thread> pool;
  for (std::size_t p = 0; p < t; ++p) {
    const std::size_t b = n * p / t, e = n * (p + 1) / t;
    if (p + 1 == t)
      f(p, b, e);
    else
      pool.emplace_back([&f, p, b, e] { f(p, b, e); });
  }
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
  const Eigen::Matrix<double, robot::kArmJoints, 1> rest = net.normalise_command(Vec7{});
  Eigen::Index row = 0;
  std::size_t global = 0;
  VectorXd r(net.regressors());
  for (const auto& t : trials) {
    if (t.steps.size() < 2) continue;
    const TrialData d = normalised(net, t);
    for (std::size_t k = 0; k + 1 < t.steps.size(); ++k, ++global) {
      if (global % stride != 0) continue;
      fill_regressor(net, d, k, rest, r);
      p.X.row(row) = r.transpose();
      p.Y.row(row) = d.y[k + 1].transpose();
      ++row;
    }
  }
  p.X.conservativeResize(row, Eigen::NoChange);
  p.Y.conservativeResize(row, Eigen::NoChange);
  return p;
}

double open_sse(const NarxNet& net, const OpenProblem& p, int threads) {
  std::vector<double> part(static_cast<std::size_t>(std::max(1, threads)), 0.0);
  const View w = view(net);
  parallel_parts(static_cast<std::size_t>(p.X.rows()), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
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

// Normal equations of the one-step problem: JtJ (lower triangle valid), Jte, sse.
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
  const model::NarxLayout l = model::narx_layout(H, net.ny(), net.nu());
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
  std::vector<Normal> parts(static_cast<std::size_t>(std::max(1, threads)));
  const View w = view(net);
  parallel_parts(static_cast<std::size_t>(p.X.rows()), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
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
    for (std::size_t s = 0; s + 1 < n; s += S) {
      const std::size_t L = std::min(H, n - 1 - s);
      if (L < 2 && s > 0) break;
      Window w;
      for (int i = 0; i < net.ny(); ++i) {
        const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(s) - i;
        w.start.y_history.push_back(t.steps[static_cast<std::size_t>(std::max<std::ptrdiff_t>(idx, 0))].palm);
      }
      for (int j = 1; j < net.nu(); ++j) {
        const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(s) - j;
        w.start.u_history.push_back(idx >= 0 ? t.steps[static_cast<std::size_t>(idx)].command : Vec7{});
      }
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
  const int np = net.parameter_count(), ny = net.ny(), nu = net.nu(), R = net.regressors();
  const std::size_t K = w.commands.size();
  std::vector<Eigen::Vector3d> yline(static_cast<std::size_t>(ny));  // newest first
  for (int i = 0; i < ny; ++i) yline[static_cast<std::size_t>(i)] = net.normalise_palm(w.start.y_history[static_cast<std::size_t>(i)]);
  std::vector<Eigen::Matrix<double, robot::kArmJoints, 1>> uline(
      static_cast<std::size_t>(nu),
      Eigen::Matrix<double, robot::kArmJoints,
                    1>::Zero());  // before a step: uline[j] = u(k-1-j); the step shifts, then uline[0] = u(k)
  for (int j = 1; j < nu; ++j)
    uline[static_cast<std::size_t>(j - 1)] = net.normalise_command(w.start.u_history[static_cast<std::size_t>(j - 1)]);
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
    for (int j = nu - 1; j > 0; --j) uline[static_cast<std::size_t>(j)] = uline[static_cast<std::size_t>(j - 1)];
    uline[0] = net.normalise_command(w.commands[k]);
    int p = 0;
    for (int i = 0; i < ny; ++i, p += 3) r.segment<3>(p) = yline[static_cast<std::size_t>(i)];
    for (int j = 0; j < nu; ++j, p += robot::kArmJoints)
      r.segment<robot::kArmJoints>(p) = uline[static_cast<std::size_t>(j)];
    const Eigen::Vector3d y = net.forward(r);
    const Eigen::Vector3d e = y - w.targets[k];
    sse += e.squaredNorm();
    if (nm) {
      net.jacobian_params(r, jd);
      const MatrixXd jr = net.jacobian_regressor(r);
      for (int i = 0; i < ny; ++i) jd.noalias() += jr.block(0, 3 * i, 3, 3) * sens[static_cast<std::size_t>(i)];
      for (int i = ny - 1; i > 0; --i) std::swap(sens[static_cast<std::size_t>(i)], sens[static_cast<std::size_t>(i - 1)]);
      sens[0] = jd;
      jc.middleRows(fill, 3) = jd;
      ec.segment<3>(fill) = e;
      fill += 3;
      if (fill + 3 > static_cast<Eigen::Index>(kChunkRows)) flush();
    }
    for (int i = ny - 1; i > 0; --i) yline[static_cast<std::size_t>(i)] = yline[static_cast<std::size_t>(i - 1)];
    yline[0] = y;
  }
  flush();
}

double closed_sse(const NarxNet& net, const std::vector<Window>& ws, int threads) {
  std::vector<double> part(static_cast<std::size_t>(std::max(1, threads)), 0.0);
  parallel_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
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
  std::vector<Normal> parts(static_cast<std::size_t>(std::max(1, threads)));
  parallel_parts(ws.size(), threads, [&](std::size_t t, std::size_t b, std::size_t e) {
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

// ---- NarxNet ----
NarxNet::NarxNet(int hidden, int ny, int nu) : hidden_(hidden), ny_(ny), nu_(nu) {
  if (hidden < 1 || hidden > model::kMaxNarxHidden || ny < 1 || ny > model::kMaxDelays || nu < 1 ||
      nu > model::kMaxDelays)
    throw std::invalid_argument(fmt::format("NARX dimensions out of range: hidden {} (1..{}), ny {} and nu {} (1..{})",
                                            hidden, model::kMaxNarxHidden, ny, nu, model::kMaxDelays));
  theta_.setZero(static_cast<Eigen::Index>(model::narx_layout(hidden, ny, nu).count));
}

NarxNet NarxNet::from_model(const model::Model& m) {
  if (m.kind != model::Kind::narx) throw std::invalid_argument("not a NARX model");
  NarxNet n(m.hidden, m.output_delays, m.input_delays);
  for (Eigen::Index i = 0; i < n.theta_.size(); ++i) n.theta_[i] = m.weights[static_cast<std::size_t>(i)];
  n.input_norm = m.input_norm;
  n.output_norm = m.output_norm;
  return n;
}

void NarxNet::to_model(model::Model& out, std::uint32_t dt_us) const {
  out.kind = model::Kind::narx;
  out.hidden = static_cast<std::uint16_t>(hidden_);
  out.output_delays = static_cast<std::uint16_t>(ny_);
  out.input_delays = static_cast<std::uint16_t>(nu_);
  out.dt_us = dt_us;
  out.input_norm = input_norm;
  out.output_norm = output_norm;
  out.weights.fill(0.0);
  for (Eigen::Index i = 0; i < theta_.size(); ++i) out.weights[static_cast<std::size_t>(i)] = theta_[i];
}

std::unique_ptr<model::Model> NarxNet::to_model_ptr(std::uint32_t dt_us) const {
  auto m = std::make_unique<model::Model>();
  to_model(*m, dt_us);
  return m;
}

void NarxNet::initialise(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const model::NarxLayout l = model::narx_layout(hidden_, ny_, nu_);
  const int R = l.regressors;
  // Nguyen-Widrow-like: rows of W1 random directions of norm beta = 0.7 H^(1/R), biases spread in [-beta, beta].
  const double beta = 0.7 * std::pow(static_cast<double>(hidden_), 1.0 / R);
  for (int h = 0; h < hidden_; ++h) {
    double norm = 0;
    for (int i = 0; i < R; ++i) {
      const double v = uniform(rng, -1, 1);
      theta_[static_cast<Eigen::Index>(l.w1) + h * R + i] = v;
      norm += v * v;
    }
    norm = std::sqrt(std::max(norm, 1e-300));
    for (int i = 0; i < R; ++i) theta_[static_cast<Eigen::Index>(l.w1) + h * R + i] *= beta / norm;
    theta_[static_cast<Eigen::Index>(l.b1) + h] = uniform(rng, -beta, beta);
  }
  const double s = 1.0 / std::sqrt(static_cast<double>(hidden_));
  for (int i = 0; i < 3 * hidden_; ++i) theta_[static_cast<Eigen::Index>(l.w2) + i] = uniform(rng, -s, s);
  for (int o = 0; o < 3; ++o) theta_[static_cast<Eigen::Index>(l.b2) + o] = 0.0;
}

void NarxNet::set_normalisation(const std::vector<dataset::Trial>& trials) {
  robot::PerArmJoint<double> su{}, su2{};
  std::array<double, 3> sy{}, sy2{};
  double n = 0;
  for (const auto& t : trials)
    for (const auto& s : t.steps) {
      for (int j = 0; j < robot::kArmJoints; ++j) {
        su[j] += s.command[j];
        su2[j] += s.command[j] * s.command[j];
      }
      for (int a = 0; a < 3; ++a) {
        sy[a] += s.palm[a];
        sy2[a] += s.palm[a] * s.palm[a];
      }
      n += 1;
    }
  if (n < 2) return;
  auto fill = [n](double sum, double sum2, double& off, double& scale) {
    off = sum / n;
    const double var = std::max(0.0, sum2 / n - off * off);
    const double sd = std::sqrt(var);
    scale = sd > 1e-9 * std::max(1.0, std::abs(off)) && sd > 1e-12 ? sd : 1.0;
  };
  for (int j = 0; j < robot::kArmJoints; ++j) fill(su[j], su2[j], input_norm.offset[j], input_norm.scale[j]);
  for (int a = 0; a < 3; ++a) fill(sy[a], sy2[a], output_norm.offset[a], output_norm.scale[a]);
}

Eigen::Vector3d NarxNet::forward(const Eigen::Ref<const VectorXd>& r, VectorXd* act) const {
  const View w = view(*this);
  VectorXd a = (w.w1 * r + w.b1).array().tanh().matrix();
  Eigen::Vector3d y = w.w2 * a + w.b2;
  if (act) *act = std::move(a);
  return y;
}

void NarxNet::jacobian_params(const Eigen::Ref<const VectorXd>& r, Eigen::Ref<MatrixXd> jac) const {
  const View w = view(*this);
  const model::NarxLayout l = model::narx_layout(hidden_, ny_, nu_);
  const int R = l.regressors;
  const VectorXd a = (w.w1 * r + w.b1).array().tanh().matrix();
  jac.setZero();
  for (int o = 0; o < 3; ++o) {
    for (int h = 0; h < hidden_; ++h) {
      const double g = w.w2(o, h) * (1.0 - a[h] * a[h]);
      jac.block(o, static_cast<Eigen::Index>(l.w1) + h * R, 1, R) = g * r.transpose();
      jac(o, static_cast<Eigen::Index>(l.b1) + h) = g;
      jac(o, static_cast<Eigen::Index>(l.w2) + o * hidden_ + h) = a[h];
    }
    jac(o, static_cast<Eigen::Index>(l.b2) + o) = 1.0;
  }
}

MatrixXd NarxNet::jacobian_regressor(const Eigen::Ref<const VectorXd>& r) const {
  const View w = view(*this);
  const VectorXd a = (w.w1 * r + w.b1).array().tanh().matrix();
  const VectorXd d = (1.0 - a.array().square()).matrix();
  return w.w2 * d.asDiagonal() * w.w1;
}

Eigen::Vector3d NarxNet::normalise_palm(const Vec3& y) const {
  Eigen::Vector3d n;
  for (int a = 0; a < 3; ++a) n[a] = (y[a] - output_norm.offset[a]) / output_norm.scale[a];
  return n;
}
Eigen::Matrix<double, robot::kArmJoints, 1> NarxNet::normalise_command(const Vec7& u) const {
  Eigen::Matrix<double, robot::kArmJoints, 1> n;
  for (int j = 0; j < robot::kArmJoints; ++j) n[j] = (u[j] - input_norm.offset[j]) / input_norm.scale[j];
  return n;
}
Vec3 NarxNet::denormalise_palm(const Eigen::Vector3d& yn) const {
  Vec3 y;
  for (int a = 0; a < 3; ++a) y[a] = yn[a] * output_norm.scale[a] + output_norm.offset[a];
  return y;
}

VectorXd NarxNet::open_loop_regressor(const dataset::Trial& trial, std::size_t k, const Vec7& u_rest) const {
  VectorXd r(regressors());
  int p = 0;
  for (int i = 0; i < ny_; ++i, p += 3) {
    const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(k) - i;
    r.segment<3>(p) = normalise_palm(trial.steps[static_cast<std::size_t>(std::max<std::ptrdiff_t>(idx, 0))].palm);
  }
  for (int j = 0; j < nu_; ++j, p += robot::kArmJoints) {
    const std::ptrdiff_t idx = static_cast<std::ptrdiff_t>(k) - j;
    r.segment<robot::kArmJoints>(p) =
        normalise_command(idx >= 0 ? trial.steps[static_cast<std::size_t>(idx)].command : u_rest);
  }
  return r;
}

// ---- rollouts ----
RolloutState rest_state(const NarxNet& net, const Vec3& y0, const Vec7& u_rest) {
  RolloutState s;
  s.y_history.assign(static_cast<std::size_t>(net.ny()), y0);
  s.u_history.assign(static_cast<std::size_t>(std::max(0, net.nu() - 1)), u_rest);
  return s;
}

Rollout rollout(const NarxNet& net, const RolloutState& start, std::span<const Vec7> commands) {
  const int ny = net.ny(), nu = net.nu();
  if (start.y_history.size() != static_cast<std::size_t>(ny) || start.u_history.size() != static_cast<std::size_t>(nu - 1))
    throw std::invalid_argument("rollout: initial state does not match the model's delays");
  Rollout out;
  out.palm.reserve(commands.size());
  out.regressors.reserve(commands.size());
  out.activations.reserve(commands.size());
  std::vector<Eigen::Vector3d> yline;
  for (const auto& y : start.y_history) yline.push_back(net.normalise_palm(y));
  std::vector<Eigen::Matrix<double, robot::kArmJoints, 1>> uline(
      static_cast<std::size_t>(nu),
      Eigen::Matrix<double, robot::kArmJoints,
                    1>::Zero());  // before a step: uline[j] = u(k-1-j); the step shifts, then uline[0] = u(k)
  for (int j = 1; j < nu; ++j) uline[static_cast<std::size_t>(j - 1)] = net.normalise_command(start.u_history[static_cast<std::size_t>(j - 1)]);
  VectorXd r(net.regressors());
  for (const Vec7& u : commands) {
    for (int j = nu - 1; j > 0; --j) uline[static_cast<std::size_t>(j)] = uline[static_cast<std::size_t>(j - 1)];
    uline[0] = net.normalise_command(u);
    int p = 0;
    for (int i = 0; i < ny; ++i, p += 3) r.segment<3>(p) = yline[static_cast<std::size_t>(i)];
    for (int j = 0; j < nu; ++j, p += robot::kArmJoints)
      r.segment<robot::kArmJoints>(p) = uline[static_cast<std::size_t>(j)];
    VectorXd a;
    const Eigen::Vector3d y = net.forward(r, &a);
    out.regressors.push_back(r);
    out.activations.push_back(std::move(a));
    out.palm.push_back(net.denormalise_palm(y));
    for (int i = ny - 1; i > 0; --i) yline[static_cast<std::size_t>(i)] = yline[static_cast<std::size_t>(i - 1)];
    yline[0] = y;
  }
  return out;
}

std::vector<Vec7> rollout_backward(const NarxNet& net, const Rollout& ro, std::span<const Vec3> dloss_dpalm,
                                   VectorXd* theta_grad) {
  const std::size_t K = ro.palm.size();
  if (dloss_dpalm.size() != K) throw std::invalid_argument("rollout_backward: one gradient per step expected");
  const int ny = net.ny(), nu = net.nu(), H = net.hidden(), R = net.regressors();
  const View w = view(net);
  const model::NarxLayout l = model::narx_layout(H, ny, nu);
  if (theta_grad && theta_grad->size() != net.parameter_count()) theta_grad->setZero(net.parameter_count());
  // gy[k] = dL / d yn(k), k = 1..K (index k-1 here): direct term plus what later steps feed back.
  std::vector<Eigen::Vector3d> gy(K);
  for (std::size_t k = 0; k < K; ++k)
    for (int a = 0; a < 3; ++a) gy[k][a] = dloss_dpalm[k][a] * net.output_norm.scale[a];
  std::vector<Vec7> gu(K, Vec7{});
  for (std::size_t kk = K; kk-- > 0;) {
    // Step kk produced yn(kk+1) from regressor r(kk).
    const Eigen::Vector3d& delta = gy[kk];
    const VectorXd& a = ro.activations[kk];
    const VectorXd dh = ((w.w2.transpose() * delta).array() * (1.0 - a.array().square())).matrix();
    if (theta_grad) {
      auto& g = *theta_grad;
      const VectorXd& r = ro.regressors[kk];
      for (int h = 0; h < H; ++h) {
        g.segment(static_cast<Eigen::Index>(l.w1) + h * R, R) += dh[h] * r;
        g[static_cast<Eigen::Index>(l.b1) + h] += dh[h];
        for (int o = 0; o < 3; ++o) g[static_cast<Eigen::Index>(l.w2) + o * H + h] += delta[o] * a[h];
      }
      g.segment<3>(static_cast<Eigen::Index>(l.b2)) += delta;
    }
    const VectorXd dr = w.w1.transpose() * dh;
    // Output delays: regressor block i is yn(kk - i); yn(m) for m >= 1 is step m-1's output.
    for (int i = 0; i < ny; ++i) {
      const std::ptrdiff_t m = static_cast<std::ptrdiff_t>(kk) - i;
      if (m >= 1) gy[static_cast<std::size_t>(m - 1)] += dr.segment<3>(3 * i);
    }
    // Input delays: block j is un(kk - j).
    for (int j = 0; j < nu; ++j) {
      const std::ptrdiff_t m = static_cast<std::ptrdiff_t>(kk) - j;
      if (m < 0) continue;
      for (int c = 0; c < robot::kArmJoints; ++c)
        gu[static_cast<std::size_t>(m)][c] +=
            dr[3 * ny + robot::kArmJoints * j + c] / net.input_norm.scale[c];
    }
  }
  return gu;
}

double rollout_loss_and_gradient(const NarxNet& net, const Vec3& y0, std::span<const Vec7> commands,
                                 const TrajectoryLoss& loss, std::vector<Vec7>* grad_commands,
                                 std::vector<Vec3>* trajectory, const Vec7& u_rest) {
  const Rollout ro = rollout(net, rest_state(net, y0, u_rest), commands);
  std::vector<Vec3> dl(ro.palm.size(), Vec3{});
  const double value = loss(ro.palm, dl);
  if (grad_commands) *grad_commands = rollout_backward(net, ro, dl);
  if (trajectory) *trajectory = ro.palm;
  return value;
}

MatrixXd rollout_jacobian_params(const NarxNet& net, const RolloutState& start, std::span<const Vec7> commands) {
  // The same forward-sensitivity recursion as window_normal, keeping every step's rows.
  const int np = net.parameter_count();
  const int ny = net.ny(), nu = net.nu();
  MatrixXd out(3 * static_cast<Eigen::Index>(commands.size()), np);
  std::vector<Eigen::Vector3d> yline;
  for (const auto& y : start.y_history) yline.push_back(net.normalise_palm(y));
  std::vector<Eigen::Matrix<double, robot::kArmJoints, 1>> uline(
      static_cast<std::size_t>(nu),
      Eigen::Matrix<double, robot::kArmJoints,
                    1>::Zero());  // before a step: uline[j] = u(k-1-j); the step shifts, then uline[0] = u(k)
  for (int j = 1; j < nu; ++j) uline[static_cast<std::size_t>(j - 1)] = net.normalise_command(start.u_history[static_cast<std::size_t>(j - 1)]);
  std::vector<MatrixXd> sens(static_cast<std::size_t>(ny), MatrixXd::Zero(3, np));
  VectorXd r(net.regressors());
  MatrixXd jd(3, np);
  for (std::size_t k = 0; k < commands.size(); ++k) {
    for (int j = nu - 1; j > 0; --j) uline[static_cast<std::size_t>(j)] = uline[static_cast<std::size_t>(j - 1)];
    uline[0] = net.normalise_command(commands[k]);
    int p = 0;
    for (int i = 0; i < ny; ++i, p += 3) r.segment<3>(p) = yline[static_cast<std::size_t>(i)];
    for (int j = 0; j < nu; ++j, p += robot::kArmJoints)
      r.segment<robot::kArmJoints>(p) = uline[static_cast<std::size_t>(j)];
    const Eigen::Vector3d y = net.forward(r);
    net.jacobian_params(r, jd);
    const MatrixXd jr = net.jacobian_regressor(r);
    for (int i = 0; i < ny; ++i) jd.noalias() += jr.block(0, 3 * i, 3, 3) * sens[static_cast<std::size_t>(i)];
    for (int i = ny - 1; i > 0; --i) std::swap(sens[static_cast<std::size_t>(i)], sens[static_cast<std::size_t>(i - 1)]);
    sens[0] = jd;
    out.middleRows(3 * static_cast<Eigen::Index>(k), 3) = jd;
    for (int i = ny - 1; i > 0; --i) yline[static_cast<std::size_t>(i)] = yline[static_cast<std::size_t>(i - 1)];
    yline[0] = y;
  }
  return out;
}

// ---- training ----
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
  NarxNet net = o.init ? *o.init : NarxNet(o.hidden, o.ny, o.nu);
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

int cli_train(const std::string& data, const std::string& out_path, const TrainOptions& options, bool json,
              std::ostream& out, std::ostream& err, const std::string& init_model) {
  try {
    dataset::DatasetReader reader(data);
    if (!reader.report().warning.empty()) err << "warning: " << reader.report().warning << '\n';
    TrainOptions o = options;
    if (!init_model.empty()) {
      std::ifstream f(init_model, std::ios::binary);
      if (!f) throw std::runtime_error(fmt::format("cannot open {}", init_model));
      std::vector<std::uint8_t> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
      auto m = std::make_unique<model::Model>();
      model::ModelError e;
      if (!model::parse(b, *m, e))
        throw std::runtime_error(fmt::format("{}: bad model: {} {}", init_model, e.field, e.reason));
      o.init = std::make_shared<const NarxNet>(NarxNet::from_model(*m));
      o.hidden = o.init->hidden();
      o.ny = o.init->ny();
      o.nu = o.init->nu();
    }
    if (!o.progress) o.progress = &err;
    TrainReport rep;
    const NarxNet net = train_narx(reader.trials(), o, &rep);
    const auto m = net.to_model_ptr(reader.info().dt_us);
    std::vector<std::uint8_t> bytes(model::serialized_size(*m));
    if (bytes.empty() || model::serialize(*m, bytes) != bytes.size())
      throw std::runtime_error("the trained model does not pass the model check (non-finite weights?)");
    {
      std::ofstream f(out_path, std::ios::binary | std::ios::trunc);
      f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      f.close();
      if (!f) throw std::runtime_error(fmt::format("cannot write {}", out_path));
    }
    const std::uint64_t fp = model::fingerprint(bytes);
    if (json) {
      nlohmann::json j;
      j["model"] = out_path;
      j["fingerprint"] = fmt::format("{:016x}", fp);
      j["hidden"] = o.hidden;
      j["ny"] = o.ny;
      j["nu"] = o.nu;
      j["weights"] = net.parameter_count();
      j["trials"] = reader.trials().size();
      j["open_epochs"] = rep.open_epochs;
      j["open_train_mse"] = rep.open_train_mse;
      j["open_val_mse"] = std::isnan(rep.open_val_mse) ? nlohmann::json(nullptr) : nlohmann::json(rep.open_val_mse);
      j["open_stop"] = rep.stop_reason_open;
      j["closed_epochs"] = rep.closed_epochs;
      j["closed_train_mse"] = rep.closed_train_mse;
      j["closed_val_mse"] =
          std::isnan(rep.closed_val_mse) ? nlohmann::json(nullptr) : nlohmann::json(rep.closed_val_mse);
      j["closed_stop"] = rep.stop_reason_closed;
      j["seconds"] = rep.seconds;
      out << j.dump(2) << '\n';
    } else {
      out << fmt::format(
          "{}: NARX hidden {} ny {} nu {} ({} weights), fingerprint {:016x}\n"
          "open loop: {} epochs ({}), train mse {:.4g}, val mse {:.4g} (normalised)\n"
          "closed loop: {} epochs ({}), train mse {:.4g}, val mse {:.4g}; {:.1f} s\n",
          out_path, o.hidden, o.ny, o.nu, net.parameter_count(), fp, rep.open_epochs, rep.stop_reason_open,
          rep.open_train_mse, rep.open_val_mse, rep.closed_epochs,
          rep.stop_reason_closed.empty() ? "skipped" : rep.stop_reason_closed, rep.closed_train_mse,
          rep.closed_val_mse, rep.seconds);
    }
    return 0;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return 1;
  }
}

}  // namespace lancio::narx
