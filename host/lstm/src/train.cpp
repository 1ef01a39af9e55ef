// Training of the host LSTM: normalisation, truncated BPTT, Adam (L2 weight decay), early stopping.
#include "lancio/host/lstm_train.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>

#include <fmt/format.h>

#include "lancio/host/dataset.hpp"
#include "pool.hpp"

namespace lancio::lstm {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Normalised copies of the sequences.
struct Normed {
  std::vector<Matrix> x, t;
};
Normed normalise(const std::vector<Sequence>& seqs, const Normalisation& norm, double dt_s) {
  Normed n;
  for (const Sequence& s : seqs) {
    if (s.u.cols() == 0) continue;
    Matrix x = normalised_inputs(s.u, norm, dt_s), t(kOutputs, s.y.cols());
    for (int a = 0; a < kOutputs; ++a)
      t.row(a) = (s.y.row(a).array() - norm.output.offset[a]) / norm.output.scale[a];
    n.x.push_back(std::move(x));
    n.t.push_back(std::move(t));
  }
  return n;
}

void check_sequences(const std::vector<Sequence>& seqs, const char* what) {
  bool any = false;
  for (const Sequence& s : seqs) {
    if (s.u.rows() != kInputs || s.y.rows() != kOutputs || s.u.cols() != s.y.cols())
      throw std::invalid_argument(fmt::format("lstm: {} sequence with bad shape", what));
    if (!s.u.allFinite() || !s.y.allFinite())
      throw std::invalid_argument(fmt::format("lstm: {} sequence with non-finite values", what));
    any = any || s.u.cols() > 0;
  }
  if (!any) throw std::invalid_argument(fmt::format("lstm: no {} data", what));
}

// Free-run squared error (normalised) of every sequence, reduced in order.
double free_run_loss(detail::Pool& pool, const Vector& theta, int hidden, const Normed& d) {
  const int n = static_cast<int>(d.x.size());
  std::vector<double> sse(static_cast<std::size_t>(n), 0.0);
  std::vector<double> count(static_cast<std::size_t>(n), 0.0);
  pool.run(n, [&](int i) {
    Tape tape;
    Matrix y;
    const Vector zero = Vector::Zero(hidden);
    forward(theta, hidden, d.x[static_cast<std::size_t>(i)], zero, zero, tape, y);
    sse[static_cast<std::size_t>(i)] = (y - d.t[static_cast<std::size_t>(i)]).squaredNorm();
    count[static_cast<std::size_t>(i)] = static_cast<double>(y.size());
  });
  double s = 0, c = 0;
  for (int i = 0; i < n; ++i) {
    s += sse[static_cast<std::size_t>(i)];
    c += count[static_cast<std::size_t>(i)];
  }
  return c > 0 ? s / c : 0.0;
}

std::string duration_text(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  if (s < 60) return fmt::format("{:.0f}s", s);
  if (s < 3600) return fmt::format("{}m{:02}s", static_cast<int>(s / 60), static_cast<int>(s) % 60);
  return fmt::format("{}h{:02}m", static_cast<int>(s / 3600), (static_cast<int>(s) / 60) % 60);
}

}  // namespace

Sequence sequence_of(const dataset::Trial& trial) {
  Sequence s;
  const auto N = static_cast<Eigen::Index>(trial.steps.size());
  if (N < 2) {
    s.u.resize(kInputs, 0);
    s.y.resize(kOutputs, 0);
    return s;
  }
  s.u.resize(kInputs, N - 1);
  s.y.resize(kOutputs, N - 1);
  for (Eigen::Index k = 0; k + 1 < N; ++k) {
    const auto& now = trial.steps[static_cast<std::size_t>(k)];
    const auto& next = trial.steps[static_cast<std::size_t>(k + 1)];
    for (int j = 0; j < kInputs; ++j) s.u(j, k) = now.command[static_cast<std::size_t>(j)];
    for (int a = 0; a < kOutputs; ++a) s.y(a, k) = next.palm[static_cast<std::size_t>(a)];
  }
  return s;
}

std::vector<Sequence> sequences_of(const std::vector<dataset::Trial>& trials) {
  std::vector<Sequence> out;
  out.reserve(trials.size());
  for (const auto& t : trials) out.push_back(sequence_of(t));
  return out;
}

Normalisation fit_normalisation(const std::vector<Sequence>& train, bool command_integral, double dt_s) {
  Normalisation n;
  n.command_integral = command_integral;
  Eigen::Matrix<double, kInputs, 1> su = Eigen::Matrix<double, kInputs, 1>::Zero(), squ = su;
  Eigen::Matrix<double, kOutputs, 1> sy = Eigen::Matrix<double, kOutputs, 1>::Zero(), sqy = sy;
  double count = 0;
  for (const Sequence& s : train) {
    su += s.u.rowwise().sum();
    sy += s.y.rowwise().sum();
    count += static_cast<double>(s.u.cols());
  }
  if (count == 0) return n;
  const Eigen::Matrix<double, kInputs, 1> mu = su / count;
  const Eigen::Matrix<double, kOutputs, 1> my = sy / count;
  for (const Sequence& s : train) {  // two passes: no cancellation in the variance
    squ += (s.u.colwise() - mu).array().square().matrix().rowwise().sum();
    sqy += (s.y.colwise() - my).array().square().matrix().rowwise().sum();
  }
  for (int j = 0; j < kInputs; ++j) {
    const double sd = std::sqrt(squ[j] / count);
    n.input.offset[static_cast<std::size_t>(j)] = mu[j];
    n.input.scale[static_cast<std::size_t>(j)] = sd > 1e-9 ? sd : 1.0;
  }
  for (int a = 0; a < kOutputs; ++a) {
    const double sd = std::sqrt(sqy[a] / count);
    n.output.offset[static_cast<std::size_t>(a)] = my[a];
    n.output.scale[static_cast<std::size_t>(a)] = sd > 1e-9 ? sd : 1.0;
  }
  if (command_integral) {
    // The integrals' statistics, from the same inputs the network will see (identity normalisation here).
    Normalisation raw;
    raw.command_integral = true;
    Eigen::Matrix<double, kInputs, 1> ss = Eigen::Matrix<double, kInputs, 1>::Zero(), sqs = ss;
    std::vector<Matrix> sums;
    for (const Sequence& s : train) {
      if (s.u.cols() == 0) continue;
      sums.push_back(normalised_inputs(s.u, raw, dt_s).bottomRows(kInputs));
      ss += sums.back().rowwise().sum();
    }
    const Eigen::Matrix<double, kInputs, 1> ms = ss / count;
    for (const Matrix& m : sums) sqs += (m.colwise() - ms).array().square().matrix().rowwise().sum();
    for (int j = 0; j < kInputs; ++j) {
      const double sd = std::sqrt(sqs[j] / count);
      n.integral.offset[static_cast<std::size_t>(j)] = ms[j];
      n.integral.scale[static_cast<std::size_t>(j)] = sd > 1e-9 ? sd : 1.0;
    }
  }
  return n;
}

std::unique_ptr<model::Model> TrainResult::model() const {
  return to_model(theta, hidden, norm, dt_us);
}

TrainResult train(const std::vector<Sequence>& train_seqs, const std::vector<Sequence>& val_seqs,
                  const TrainOptions& o, const std::function<void(const EpochReport&)>& progress) {
  if (o.hidden <= 0 || o.hidden > model::kMaxLstmHidden)
    throw std::invalid_argument(fmt::format("lstm: hidden must be in 1..{}", model::kMaxLstmHidden));
  if (!(o.lr > 0) || !(o.beta1 >= 0 && o.beta1 < 1) || !(o.beta2 >= 0 && o.beta2 < 1) || !(o.eps > 0) ||
      !(o.weight_decay >= 0) || o.window < 1 || o.batch < 1 || o.patience < 1 || o.max_epochs < 1 ||
      !(o.clip >= 0) || o.threads < 1)
    throw std::invalid_argument(
        "lstm: bad training options (lr > 0, 0 <= beta < 1, eps > 0, wd >= 0, window, "
        "batch, patience, max-epochs, threads >= 1)");
  check_sequences(train_seqs, "training");
  check_sequences(val_seqs, "validation");

  const auto t0 = Clock::now();
  TrainResult r;
  r.hidden = o.hidden;
  r.dt_us = o.dt_us;
  const double dt_s = static_cast<double>(o.dt_us) * 1e-6;
  r.norm = fit_normalisation(train_seqs, o.command_integral, dt_s);
  const Normed tr = normalise(train_seqs, r.norm, dt_s);
  const Normed va = normalise(val_seqs, r.norm, dt_s);
  detail::Pool pool(o.threads);

  Vector theta = init_parameters(o.hidden, o.seed, o.command_integral);
  const Eigen::Index P = theta.size();
  Vector m = Vector::Zero(P), v = Vector::Zero(P), grad(P);
  std::mt19937_64 rng(o.seed ^ 0x9e3779b97f4a7c15ULL);
  double b1t = 1.0, b2t = 1.0;

  r.theta = theta;
  r.best_val_loss = free_run_loss(pool, theta, o.hidden, va);
  r.best_epoch = 0;
  r.train_loss_at_best = std::numeric_limits<double>::quiet_NaN();
  if (!std::isfinite(r.best_val_loss)) r.best_val_loss = std::numeric_limits<double>::infinity();

  const int ntrain = static_cast<int>(tr.x.size());
  const int B = std::min(o.batch, ntrain);
  std::vector<int> order(static_cast<std::size_t>(ntrain));
  for (int i = 0; i < ntrain; ++i) order[static_cast<std::size_t>(i)] = i;
  // Per-slot workspace of a batch.
  std::vector<Tape> tapes(static_cast<std::size_t>(B));
  std::vector<Vector> grads(static_cast<std::size_t>(B)), hs(static_cast<std::size_t>(B)),
      cs(static_cast<std::size_t>(B));
  std::vector<double> sse(static_cast<std::size_t>(B)), elems(static_cast<std::size_t>(B));
  const Vector zero = Vector::Zero(o.hidden);
  r.stop_reason = "max-epochs";

  for (int epoch = 1; epoch <= o.max_epochs; ++epoch) {
    const auto te = Clock::now();
    for (int i = ntrain - 1; i > 0; --i)
      std::swap(order[static_cast<std::size_t>(i)],
                order[static_cast<std::size_t>(rng() % (static_cast<std::uint64_t>(i) + 1))]);
    double epoch_sse = 0, epoch_elems = 0;
    bool diverged = false;
    for (int b0 = 0; b0 < ntrain && !diverged; b0 += B) {
      const int nb = std::min(B, ntrain - b0);
      Eigen::Index maxlen = 0;
      for (int s = 0; s < nb; ++s) {
        const auto id = static_cast<std::size_t>(order[static_cast<std::size_t>(b0 + s)]);
        maxlen = std::max(maxlen, tr.x[id].cols());
        hs[static_cast<std::size_t>(s)] = zero;
        cs[static_cast<std::size_t>(s)] = zero;
      }
      for (Eigen::Index w0 = 0; w0 < maxlen; w0 += o.window) {
        pool.run(nb, [&](int s) {
          const auto slot = static_cast<std::size_t>(s);
          const auto id = static_cast<std::size_t>(order[static_cast<std::size_t>(b0 + s)]);
          Vector& g = grads[slot];
          g.setZero(P);
          sse[slot] = 0;
          elems[slot] = 0;
          const Eigen::Index len = std::min<Eigen::Index>(o.window, tr.x[id].cols() - w0);
          if (len <= 0) return;
          Matrix y;
          const bool carry = o.state == StateMode::carry;
          forward(theta, o.hidden, tr.x[id].middleCols(w0, len), carry ? hs[slot] : zero,
                  carry ? cs[slot] : zero, tapes[slot], y);
          const Matrix err = y - tr.t[id].middleCols(w0, len);
          sse[slot] = err.squaredNorm();
          elems[slot] = static_cast<double>(err.size());
          backward(theta, tapes[slot], 2.0 * err, zero, zero, g);  // dL/dy of the SUM; scaled below
          hs[slot] = tapes[slot].h.col(len);
          cs[slot] = tapes[slot].c.col(len);
        });
        double wsse = 0, welems = 0;
        grad.setZero();
        for (int s = 0; s < nb; ++s) {  // fixed reduction order
          const auto slot = static_cast<std::size_t>(s);
          if (elems[slot] == 0) continue;
          wsse += sse[slot];
          welems += elems[slot];
          grad += grads[slot];
        }
        if (welems == 0) continue;
        epoch_sse += wsse;
        epoch_elems += welems;
        grad /= welems;
        if (o.weight_decay > 0) grad += o.weight_decay * theta;
        if (!grad.allFinite()) {
          diverged = true;
          break;
        }
        if (o.clip > 0) {
          const double gn = grad.norm();
          if (gn > o.clip) grad *= o.clip / gn;
        }
        // Adam (PyTorch): theta -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
        b1t *= o.beta1;
        b2t *= o.beta2;
        m = o.beta1 * m + (1.0 - o.beta1) * grad;
        v = o.beta2 * v + (1.0 - o.beta2) * grad.cwiseAbs2();
        const double step = o.lr / (1.0 - b1t);
        const double bc2 = std::sqrt(1.0 - b2t);
        theta.array() -= step * m.array() / (v.array().sqrt() / bc2 + o.eps);
      }
    }
    EpochReport rep;
    rep.epoch = epoch;
    rep.max_epochs = o.max_epochs;
    rep.train_loss = epoch_elems > 0 ? epoch_sse / epoch_elems : 0.0;
    rep.val_loss = diverged || !theta.allFinite() ? std::numeric_limits<double>::quiet_NaN()
                                                  : free_run_loss(pool, theta, o.hidden, va);
    r.epochs = epoch;
    const bool bad = !std::isfinite(rep.val_loss) || !std::isfinite(rep.train_loss);
    if (!bad && rep.val_loss < r.best_val_loss) {
      r.best_val_loss = rep.val_loss;
      r.best_epoch = epoch;
      r.train_loss_at_best = rep.train_loss;
      r.theta = theta;
    }
    rep.best_val_loss = r.best_val_loss;
    rep.best_epoch = r.best_epoch;
    rep.seconds = since(te);
    rep.elapsed = since(t0);
    const double per_epoch = rep.elapsed / epoch;
    rep.eta_patience =
        std::max(0, std::min(o.patience - (epoch - r.best_epoch), o.max_epochs - epoch)) * per_epoch;
    rep.eta_max = (o.max_epochs - epoch) * per_epoch;
    r.history.push_back(rep);
    if (progress) progress(rep);
    if (bad) {
      r.stop_reason = "diverged";
      break;
    }
    if (epoch - r.best_epoch >= o.patience) {
      r.stop_reason = "patience";
      break;
    }
  }
  r.seconds = since(t0);
  return r;
}

FreeRunMetrics evaluate(const Vector& theta, int hidden, const Normalisation& norm,
                        const std::vector<Sequence>& seqs, int threads, double dt_s) {
  detail::Pool pool(std::max(1, threads));
  const int n = static_cast<int>(seqs.size());
  struct Acc {
    double sse_n = 0, sse = 0, dist = 0, final_dist = 0, steps = 0;
  };
  std::vector<Acc> acc(static_cast<std::size_t>(n));
  pool.run(n, [&](int i) {
    const Sequence& s = seqs[static_cast<std::size_t>(i)];
    const Eigen::Index T = s.u.cols();
    if (T == 0) return;
    const Matrix x = normalised_inputs(s.u, norm, dt_s);
    Tape tape;
    Matrix yn;
    const Vector zero = Vector::Zero(hidden);
    forward(theta, hidden, x, zero, zero, tape, yn);
    Acc& a = acc[static_cast<std::size_t>(i)];
    for (Eigen::Index k = 0; k < T; ++k) {
      double d2 = 0;
      for (int c = 0; c < kOutputs; ++c) {
        const double sc = norm.output.scale[static_cast<std::size_t>(c)];
        const double y = yn(c, k) * sc + norm.output.offset[static_cast<std::size_t>(c)];
        const double e = y - s.y(c, k);
        d2 += e * e;
        a.sse_n += (e / sc) * (e / sc);
      }
      a.sse += d2;
      a.dist += std::sqrt(d2);
      if (k == T - 1) a.final_dist = std::sqrt(d2);
    }
    a.steps = static_cast<double>(T);
  });
  FreeRunMetrics m;
  double sse_n = 0, sse = 0, dist = 0, final_dist = 0, steps = 0, seqs_used = 0;
  for (const Acc& a : acc) {
    if (a.steps == 0) continue;
    sse_n += a.sse_n;
    sse += a.sse;
    dist += a.dist;
    final_dist += a.final_dist;
    steps += a.steps;
    seqs_used += 1;
  }
  if (steps == 0) return m;
  m.loss = sse_n / (steps * kOutputs);
  m.rmse_m = std::sqrt(sse / steps);
  m.mean_error_m = dist / steps;
  m.final_error_m = final_dist / seqs_used;
  m.steps = static_cast<std::size_t>(steps);
  return m;
}

FreeRunMetrics evaluate(const model::Model& mdl, const std::vector<Sequence>& seqs, int threads) {
  if (mdl.kind != model::Kind::lstm) throw std::invalid_argument("lstm: the model is not an LSTM");
  return evaluate(parameters_of(mdl), mdl.hidden, normalisation_of(mdl), seqs, threads,
                  static_cast<double>(mdl.dt_us) * 1e-6);
}

std::string format_progress(const EpochReport& r) {
  return fmt::format(
      "epoch {:>4}/{}  train {:.4e}  val {:.4e}  best {:.4e} @{}  {:.2f} s/epoch  eta {} (patience) .. {} "
      "(max)",
      r.epoch, r.max_epochs, r.train_loss, r.val_loss, r.best_val_loss, r.best_epoch, r.seconds,
      duration_text(r.eta_patience), duration_text(r.eta_max));
}

}  // namespace lancio::lstm
