// The host NARX network and its closed-loop rollouts (narx.hpp).
#include "lancio/host/narx.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include <fmt/format.h>

namespace lancio::narx {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

double uniform01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}
double uniform(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * uniform01(rng);
}

// Views of theta in the model layout.
struct View {
  Eigen::Map<const RowMat> w1, w2;
  Eigen::Map<const VectorXd> b1, b2;
};
View view(const NarxNet& n) {
  const model::NarxLayout l = n.layout();
  const double* p = n.parameters().data();
  return {{p + l.w1, l.hidden, l.regressors}, {p + l.w2, 3, l.hidden}, {p + l.b1, l.hidden}, {p + l.b2, 3}};
}

// Mean and standard deviation of a channel (scale 1 when it is constant).
struct Moments {
  double sum = 0, sum2 = 0;
  void add(double v) {
    sum += v;
    sum2 += v * v;
  }
  void fill(double n, double& off, double& scale) const {
    off = sum / n;
    const double sd = std::sqrt(std::max(0.0, sum2 / n - off * off));
    scale = sd > 1e-9 * std::max(1.0, std::abs(off)) && sd > 1e-12 ? sd : 1.0;
  }
};

}  // namespace

// ---- NarxNet ----
NarxNet::NarxNet(int hidden, int ny, int nu, bool command_integral, double dt_s)
    : hidden_(hidden), ny_(ny), nu_(nu), integral_(command_integral), dt_s_(dt_s) {
  if (hidden < 1 || hidden > model::kMaxNarxHidden || ny < (command_integral ? 0 : 1) ||
      ny > model::kMaxDelays || nu < 1 || nu > model::kMaxDelays)
    throw std::invalid_argument(
        fmt::format("NARX dimensions out of range: hidden {} (1..{}), ny {} (1..{}, or 0 with the command "
                    "integral), nu {} (1..{})",
                    hidden, model::kMaxNarxHidden, ny, model::kMaxDelays, nu, model::kMaxDelays));
  if (!(dt_s > 0)) throw std::invalid_argument("NARX step must be > 0 s");
  theta_.setZero(static_cast<Eigen::Index>(layout().count));
}

NarxNet NarxNet::from_model(const model::Model& m) {
  if (m.kind != model::Kind::narx) throw std::invalid_argument("not a NARX model");
  NarxNet n(m.hidden, m.output_delays, m.input_delays, m.command_integral,
            static_cast<double>(m.dt_us) * 1e-6);
  for (Eigen::Index i = 0; i < n.theta_.size(); ++i) n.theta_[i] = m.weights[static_cast<std::size_t>(i)];
  n.input_norm = m.input_norm;
  n.output_norm = m.output_norm;
  if (m.command_integral) n.integral_norm = m.integral_norm;
  return n;
}

void NarxNet::to_model(model::Model& out) const {
  out.kind = model::Kind::narx;
  out.hidden = static_cast<std::uint16_t>(hidden_);
  out.output_delays = static_cast<std::uint16_t>(ny_);
  out.input_delays = static_cast<std::uint16_t>(nu_);
  out.command_integral = integral_;
  out.dt_us = static_cast<std::uint32_t>(std::lround(dt_s_ * 1e6));
  out.input_norm = input_norm;
  out.output_norm = output_norm;
  out.integral_norm = integral_ ? integral_norm : model::Normalisation<7>{};
  out.weights.fill(0.0);
  for (Eigen::Index i = 0; i < theta_.size(); ++i) out.weights[static_cast<std::size_t>(i)] = theta_[i];
}

std::unique_ptr<model::Model> NarxNet::to_model_ptr() const {
  auto m = std::make_unique<model::Model>();
  to_model(*m);
  return m;
}

void NarxNet::initialise(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  const model::NarxLayout l = layout();
  const int R = l.regressors;
  // Nguyen-Widrow-like: rows of W1 random directions of norm beta = 0.7 H^(1/R), biases spread in [-beta,
  // beta].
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
  std::array<Moments, 7> u{}, s{};
  std::array<Moments, 3> y{};
  double n = 0;
  for (const auto& t : trials) {
    Vec7 sum{};
    for (const auto& st : t.steps) {
      for (int j = 0; j < 7; ++j) {
        u[j].add(st.command[j]);
        sum[j] += st.command[j] * dt_s_;  // s(k) includes u(k), as the regressor of step k
        s[j].add(sum[j]);
      }
      for (int a = 0; a < 3; ++a) y[a].add(st.palm[a]);
      n += 1;
    }
  }
  if (n < 2) return;
  for (int j = 0; j < 7; ++j) u[j].fill(n, input_norm.offset[j], input_norm.scale[j]);
  for (int a = 0; a < 3; ++a) y[a].fill(n, output_norm.offset[a], output_norm.scale[a]);
  if (integral_)
    for (int j = 0; j < 7; ++j) s[j].fill(n, integral_norm.offset[j], integral_norm.scale[j]);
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
  const model::NarxLayout l = layout();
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
Eigen::Matrix<double, 7, 1> NarxNet::normalise_command(const Vec7& u) const {
  Eigen::Matrix<double, 7, 1> n;
  for (int j = 0; j < 7; ++j) n[j] = (u[j] - input_norm.offset[j]) / input_norm.scale[j];
  return n;
}
Eigen::Matrix<double, 7, 1> NarxNet::normalise_integral(const Vec7& s) const {
  Eigen::Matrix<double, 7, 1> n;
  for (int j = 0; j < 7; ++j) n[j] = (s[j] - integral_norm.offset[j]) / integral_norm.scale[j];
  return n;
}
Vec3 NarxNet::denormalise_palm(const Eigen::Vector3d& yn) const {
  Vec3 y;
  for (int a = 0; a < 3; ++a) y[a] = yn[a] * output_norm.scale[a] + output_norm.offset[a];
  return y;
}

VectorXd NarxNet::open_loop_regressor(const dataset::Trial& trial, std::size_t k, const Vec7& u_rest) const {
  if (trial.steps.empty() || k >= trial.steps.size())
    throw std::invalid_argument("open_loop_regressor: step outside the trial");
  DelayLines lines(*this, rest_state(*this, trial.steps[0].palm, u_rest));
  for (std::size_t i = 0; i < k; ++i) {
    lines.push_command(trial.steps[i].command);
    lines.push_output(normalise_palm(trial.steps[i + 1].palm));
  }
  lines.push_command(trial.steps[k].command);
  VectorXd r(regressors());
  lines.regressor(r);
  return r;
}

// ---- delay lines and rollouts ----
RolloutState rest_state(const NarxNet& net, const Vec3& y0, const Vec7& u_rest) {
  RolloutState s;
  s.y_history.assign(static_cast<std::size_t>(net.ny()), y0);
  s.u_history.assign(static_cast<std::size_t>(std::max(0, net.nu() - 1)), u_rest);
  return s;
}

DelayLines::DelayLines(const NarxNet& net, const RolloutState& start)
    : net_(&net), sum_(start.command_integral) {
  if (start.y_history.size() != static_cast<std::size_t>(net.ny()) ||
      start.u_history.size() != static_cast<std::size_t>(net.nu() - 1))
    throw std::invalid_argument("rollout: initial state does not match the model's delays");
  for (const auto& y : start.y_history) y_.push_back(net.normalise_palm(y));
  // Before a step u_[j] = u(k-1-j); push_command shifts, then u_[0] = u(k).
  u_.assign(static_cast<std::size_t>(net.nu()), Eigen::Matrix<double, 7, 1>::Zero());
  for (int j = 1; j < net.nu(); ++j)
    u_[static_cast<std::size_t>(j - 1)] =
        net.normalise_command(start.u_history[static_cast<std::size_t>(j - 1)]);
}

void DelayLines::push_command(const Vec7& u) {
  for (std::size_t j = u_.size() - 1; j > 0; --j) u_[j] = u_[j - 1];
  u_[0] = net_->normalise_command(u);
  for (int j = 0; j < 7; ++j) sum_[j] += u[j] * net_->dt_s();
}

void DelayLines::regressor(Eigen::Ref<VectorXd> r) const {
  int p = 0;
  for (const auto& y : y_) {
    r.segment<3>(p) = y;
    p += 3;
  }
  for (const auto& u : u_) {
    r.segment<7>(p) = u;
    p += 7;
  }
  if (net_->command_integral()) r.segment<7>(p) = net_->normalise_integral(sum_);
}

void DelayLines::push_output(const Eigen::Vector3d& yn) {
  if (y_.empty()) return;  // no output feedback (ny = 0)
  for (std::size_t i = y_.size() - 1; i > 0; --i) y_[i] = y_[i - 1];
  y_[0] = yn;
}

Rollout rollout(const NarxNet& net, const RolloutState& start, std::span<const Vec7> commands) {
  DelayLines lines(net, start);
  Rollout out;
  out.palm.reserve(commands.size());
  out.regressors.reserve(commands.size());
  out.activations.reserve(commands.size());
  VectorXd r(net.regressors());
  for (const Vec7& u : commands) {
    lines.push_command(u);
    lines.regressor(r);
    VectorXd a;
    const Eigen::Vector3d y = net.forward(r, &a);
    out.regressors.push_back(r);
    out.activations.push_back(std::move(a));
    out.palm.push_back(net.denormalise_palm(y));
    lines.push_output(y);
  }
  return out;
}

std::vector<Vec7> rollout_backward(const NarxNet& net, const Rollout& ro, std::span<const Vec3> dloss_dpalm,
                                   VectorXd* theta_grad) {
  const std::size_t K = ro.palm.size();
  if (dloss_dpalm.size() != K)
    throw std::invalid_argument("rollout_backward: one gradient per step expected");
  const int ny = net.ny(), nu = net.nu(), H = net.hidden(), R = net.regressors();
  const View w = view(net);
  const model::NarxLayout l = net.layout();
  if (theta_grad && theta_grad->size() != net.parameter_count()) theta_grad->setZero(net.parameter_count());
  // gy[k] = dL / d yn(k), k = 1..K (index k-1 here): direct term plus what later steps feed back.
  std::vector<Eigen::Vector3d> gy(K);
  for (std::size_t k = 0; k < K; ++k)
    for (int a = 0; a < 3; ++a) gy[k][a] = dloss_dpalm[k][a] * net.output_norm.scale[a];
  std::vector<Vec7> gu(K, Vec7{});
  // The integral regressor of step t depends on every u(m), m <= t: its gradient reaches u(m) through the
  // running sum of the integral blocks of steps t >= m.
  Eigen::Matrix<double, 7, 1> g_integral = Eigen::Matrix<double, 7, 1>::Zero();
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
      for (int c = 0; c < 7; ++c)
        gu[static_cast<std::size_t>(m)][c] += dr[3 * ny + 7 * j + c] / net.input_norm.scale[c];
    }
    if (net.command_integral()) {
      g_integral += dr.segment<7>(net.integral_offset());
      for (int c = 0; c < 7; ++c) gu[kk][c] += g_integral[c] * net.dt_s() / net.integral_norm.scale[c];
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

MatrixXd rollout_jacobian_params(const NarxNet& net, const RolloutState& start,
                                 std::span<const Vec7> commands) {
  // Forward sensitivities: d yn(k+1)/d theta = direct term + sum_i d yn/d (output block i) * sens[i].
  const int np = net.parameter_count(), ny = net.ny();
  MatrixXd out(3 * static_cast<Eigen::Index>(commands.size()), np);
  DelayLines lines(net, start);
  std::vector<MatrixXd> sens(static_cast<std::size_t>(ny), MatrixXd::Zero(3, np));  // newest first
  VectorXd r(net.regressors());
  MatrixXd jd(3, np);
  for (std::size_t k = 0; k < commands.size(); ++k) {
    lines.push_command(commands[k]);
    lines.regressor(r);
    const Eigen::Vector3d y = net.forward(r);
    net.jacobian_params(r, jd);
    const MatrixXd jr = net.jacobian_regressor(r);
    for (int i = 0; i < ny; ++i) jd.noalias() += jr.block(0, 3 * i, 3, 3) * sens[static_cast<std::size_t>(i)];
    for (int i = ny - 1; i > 0; --i)
      std::swap(sens[static_cast<std::size_t>(i)], sens[static_cast<std::size_t>(i - 1)]);
    if (ny > 0) sens[0] = jd;
    out.middleRows(3 * static_cast<Eigen::Index>(k), 3) = jd;
    lines.push_output(y);
  }
  return out;
}

}  // namespace lancio::narx
