#pragma once
// Fixed-capacity inference kernels for the models of model.hpp (docs/design.md "NARX", "LSTM"): the
// host's planner and lancio-rt's loop run this same code, so a plan's predicted palm is what the controller
// predicts.
//
// Configuration apart from workspace: a kernel binds to a Model (which must outlive it and not change while
// bound) and owns only its state (delay lines, h, c) and scratch, all in fixed-capacity storage sized by the
// template parameters. No step ever allocates or resizes. Callers use physical units: commands in deg/s or Nm
// (as the plan's joint modes say), palm in m; the model's normalisation is applied inside.
//
// Header-only on purpose: the kernels are templates on their capacity, and a test that defines
// EIGEN_RUNTIME_NO_MALLOC checks the very code it compiles.
#include <Eigen/Core>
#include <array>
#include <cmath>
#include <limits>
#include <span>

#include "lancio/common/error.hpp"
#include "lancio/common/model.hpp"

namespace lancio::model {

using Command = std::array<double, kInputs>;  // deg/s or Nm per arm joint
using Palm = std::array<double, kOutputs>;    // m, world frame
// jacobian[a][j]: palm coordinate a (m) per unit of joint j's command integrated over time (deg for a
// velocity joint: m per degree of commanded joint motion).
using PalmJacobian = std::array<std::array<double, kInputs>, kOutputs>;

namespace detail {
inline Palm nan_palm() {
  const double n = std::numeric_limits<double>::quiet_NaN();
  return {n, n, n};
}
// Binds `model` if it is valid and of `kind`; the capacity checks are the kernel's own.
inline Status check_for_kernel(const Model& model, Kind kind, ModelError* why) {
  ModelError e;
  if (!check(model, e)) {
    if (why) *why = e;
    return Errc::invalid_argument;
  }
  if (model.kind != kind) {
    if (why) *why = {"kind", kind == Kind::narx ? "is not narx" : "is not lstm", -1};
    return Errc::invalid_argument;
  }
  return {};
}
}  // namespace detail

// NARX: y(t+1) = W2 tanh(W1 r(t) + b1) + b2, r(t) = [y(t), ..., y(t-ny+1), u(t), ..., u(t-nu+1)] and, with
// the command integral, s(t) = sum_{i<=t} u(i) dt (normalised), with tapped delay lines as fixed ring
// buffers.
template <int MaxHidden = kMaxNarxHidden, int MaxOutputDelays = kMaxDelays, int MaxInputDelays = kMaxDelays>
class NarxKernel {
 public:
  static constexpr int kMaxRegressors = kOutputs * MaxOutputDelays + kInputs * MaxInputDelays + kInputs;

  // Binds the kernel to a NARX model and resets it to the model's zero (normalised offsets). Refuses
  // (invalid_argument) a model that fails check() or is not a NARX, and (out_of_range) one larger than this
  // kernel's capacity; `why` names the field. Not for the loop: checks every weight. No allocation.
  Status configure(const Model& model, ModelError* why = nullptr) {
    if (Status s = detail::check_for_kernel(model, Kind::narx, why); !s) return s;
    if (model.hidden > MaxHidden || model.output_delays > MaxOutputDelays ||
        model.input_delays > MaxInputDelays) {
      if (why)
        *why = {model.hidden > MaxHidden                ? "hidden"
                : model.output_delays > MaxOutputDelays ? "output_delays"
                                                        : "input_delays",
                "exceeds this kernel's capacity", -1};
      return Errc::out_of_range;
    }
    model_ = &model;
    hidden_ = model.hidden;
    ny_ = model.output_delays;
    nu_ = model.input_delays;
    integral_ = model.command_integral;
    dt_s_ = static_cast<double>(model.dt_us) * 1e-6;
    regressor_.setZero(kOutputs * ny_ + kInputs * nu_ + (integral_ ? kInputs : 0));
    hidden_act_.setZero(hidden_);
    reset(model.output_norm.offset, model.input_norm.offset);
    return {};
  }
  // Whether a model is bound, and which. Real-time safe: no allocation.
  bool configured() const { return model_ != nullptr; }
  const Model* model() const { return model_; }

  // Fills every delay with the initial palm position y0 (m) and command u0 (the setup posture at rest), and
  // zeroes the command integral (the plan starts at the setup posture). Real-time safe: no allocation.
  void reset(const Palm& y0, const Command& u0) {
    if (!model_) return;
    command_sum_.fill(0.0);
    const Palm yn = normalise_palm(y0);
    const Command un = normalise_command(u0);
    for (int k = 0; k < ny_; ++k) y_line_[k] = yn;
    for (int k = 0; k < nu_; ++k) u_line_[k] = un;
    y_head_ = 0;
    u_head_ = 0;
  }

  // Closed loop: applies u(t), returns the predicted palm y(t+1) (m) and feeds it back as the newest output
  // delay. An unconfigured kernel returns NaN. Real-time safe: no allocation.
  Palm step(const Command& u) {
    if (!model_) return detail::nan_palm();
    return advance(u);
  }

  // Open loop (series-parallel): first replaces the newest output delay y(t) by the measured palm y_now (m)
  // at the tick u(t) starts, then steps as above. Called every tick, every output delay is a measurement; the
  // two overloads can be mixed. Real-time safe: no allocation.
  Palm step(const Command& u, const Palm& y_now) {
    if (!model_) return detail::nan_palm();
    if (ny_ > 0) y_line_[y_head_] = normalise_palm(y_now);
    return advance(u);
  }

 private:
  Palm normalise_palm(const Palm& y) const {
    Palm n;
    for (int a = 0; a < kOutputs; ++a)
      n[a] = (y[a] - model_->output_norm.offset[a]) / model_->output_norm.scale[a];
    return n;
  }
  Command normalise_command(const Command& u) const {
    Command n;
    for (int j = 0; j < kInputs; ++j)
      n[j] = (u[j] - model_->input_norm.offset[j]) / model_->input_norm.scale[j];
    return n;
  }

  Palm advance(const Command& u) {
    u_head_ = u_head_ + 1 == nu_ ? 0 : u_head_ + 1;
    u_line_[u_head_] = normalise_command(u);
    // Gather the regressor, newest first: outputs then inputs.
    int r = 0;
    for (int k = 0, s = y_head_; k < ny_; ++k, s = s == 0 ? ny_ - 1 : s - 1)
      for (int a = 0; a < kOutputs; ++a) regressor_[r++] = y_line_[s][a];
    for (int k = 0, s = u_head_; k < nu_; ++k, s = s == 0 ? nu_ - 1 : s - 1)
      for (int j = 0; j < kInputs; ++j) regressor_[r++] = u_line_[s][j];
    if (integral_) {
      for (int j = 0; j < kInputs; ++j) {
        command_sum_[j] += u[j] * dt_s_;
        regressor_[r++] =
            (command_sum_[j] - model_->integral_norm.offset[j]) / model_->integral_norm.scale[j];
      }
    }

    const NarxWeights w = narx_weights(*model_);
    hidden_act_.noalias() = w.w1 * regressor_;
    hidden_act_ = (hidden_act_ + w.b1).array().tanh().matrix();
    Eigen::Matrix<double, kOutputs, 1> yn = w.b2;
    yn.noalias() += w.w2 * hidden_act_;

    Palm y;
    if (ny_ > 0) {
      y_head_ = y_head_ + 1 == ny_ ? 0 : y_head_ + 1;
      for (int a = 0; a < kOutputs; ++a) y_line_[y_head_][a] = yn[a];
    }
    for (int a = 0; a < kOutputs; ++a)
      y[a] = yn[a] * model_->output_norm.scale[a] + model_->output_norm.offset[a];
    return y;
  }

  const Model* model_ = nullptr;
  int hidden_ = 0, ny_ = 0, nu_ = 0;
  bool integral_ = false;
  double dt_s_ = 0.01;
  Command command_sum_{};                         // s(t), physical units (deg for velocity joints)
  std::array<Palm, MaxOutputDelays> y_line_{};    // normalised outputs; y_line_[y_head_] = y(t)
  std::array<Command, MaxInputDelays> u_line_{};  // normalised inputs; u_line_[u_head_] = u(t) after a step
  int y_head_ = 0, u_head_ = 0;
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxRegressors, 1> regressor_;
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, MaxHidden, 1> hidden_act_;
};

// LSTM (PyTorch nn.LSTM semantics, gate order i, f, g, o) + linear head:
//   z = W_ih x_n + W_hh h + b; i = σ(z_i), f = σ(z_f), g = tanh(z_g), o = σ(z_o);
//   c = f ⊙ c + i ⊙ g; h = o ⊙ tanh(c); y_n = W_out h + b_out,
// with x_n = u_n(t), or [u_n(t), s_n(t)] with the command integral s(t) = sum_{i<=t} u(i) dt.
template <int MaxHidden = kMaxLstmHidden>
class LstmKernel {
 public:
  // Binds the kernel to an LSTM model and resets it. Refuses (invalid_argument) a model that fails check() or
  // is not an LSTM, and (out_of_range) one with more hidden units than MaxHidden. Not for the loop: checks
  // every weight. No allocation.
  Status configure(const Model& model, ModelError* why = nullptr) {
    if (Status s = detail::check_for_kernel(model, Kind::lstm, why); !s) return s;
    if (model.hidden > MaxHidden) {
      if (why) *why = {"hidden", "exceeds this kernel's capacity", -1};
      return Errc::out_of_range;
    }
    model_ = &model;
    hidden_ = model.hidden;
    integral_ = model.command_integral;
    dt_s_ = static_cast<double>(model.dt_us) * 1e-6;
    x_.setZero(integral_ ? 2 * kInputs : kInputs);
    gates_.setZero(4 * hidden_);
    h_.setZero(hidden_);
    c_.setZero(hidden_);
    command_sum_.fill(0.0);
    return {};
  }
  // Whether a model is bound, and which. Real-time safe: no allocation.
  bool configured() const { return model_ != nullptr; }
  const Model* model() const { return model_; }

  // Zeroes the hidden and cell states (h = c = 0, as in training) and the command integral (the plan starts
  // at the setup posture). Real-time safe: no allocation.
  void reset() {
    h_.setZero();
    c_.setZero();
    command_sum_.fill(0.0);
  }

  // Applies u(t) (physical units), returns the predicted palm y(t+1) (m). An unconfigured kernel returns NaN.
  // Real-time safe: no allocation.
  Palm step(const Command& u) {
    if (!model_) return detail::nan_palm();
    for (int j = 0; j < kInputs; ++j)
      x_[j] = (u[j] - model_->input_norm.offset[j]) / model_->input_norm.scale[j];
    if (integral_) {
      for (int j = 0; j < kInputs; ++j) {
        command_sum_[j] += u[j] * dt_s_;
        x_[kInputs + j] =
            (command_sum_[j] - model_->integral_norm.offset[j]) / model_->integral_norm.scale[j];
      }
    }
    const LstmWeights w = lstm_weights(*model_);
    const int n = hidden_;
    gates_.noalias() = w.w_ih * x_;
    gates_.noalias() += w.w_hh * h_;
    gates_ += w.b;
    // tanh vectorises well in Eigen; the sigmoids are faster as scalar std::exp (glibc) than Eigen's pexp.
    gates_.segment(2 * n, n).array() = gates_.segment(2 * n, n).array().tanh();
    double* z = gates_.data();
    for (int k = 0; k < n; ++k) {
      const double i = 1.0 / (1.0 + std::exp(-z[k]));
      const double f = 1.0 / (1.0 + std::exp(-z[n + k]));
      z[3 * n + k] = 1.0 / (1.0 + std::exp(-z[3 * n + k]));  // o
      c_[k] = f * c_[k] + i * z[2 * n + k];
    }
    h_.array() = gates_.segment(3 * n, n).array() * c_.array().tanh();
    Eigen::Matrix<double, kOutputs, 1> yn = w.b_out;
    yn.noalias() += w.w_out * h_;
    Palm y;
    for (int a = 0; a < kOutputs; ++a)
      y[a] = yn[a] * model_->output_norm.scale[a] + model_->output_norm.offset[a];
    return y;
  }

 private:
  const Model* model_ = nullptr;
  int hidden_ = 0;
  bool integral_ = false;
  double dt_s_ = 0.01;
  Command command_sum_{};  // s(t), physical units (deg for velocity joints)
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 2 * kInputs, 1> x_;  // the normalised inputs of a step
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 4 * MaxHidden, 1> gates_;
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, MaxHidden, 1> h_, c_;
};

// Either kernel behind one interface, for code that runs whatever model it was given (lancio-rt, the
// planner). About 6 KB of state at the default capacities.
class Predictor {
 public:
  // Binds the kernel of the model's kind. Not for the loop (see the kernels' configure). No allocation.
  Status configure(const Model& model, ModelError* why = nullptr) {
    const Status s = model.kind == Kind::lstm ? lstm_.configure(model, why) : narx_.configure(model, why);
    if (s) kind_ = model.kind;
    return s;
  }
  // The kind of the model bound last (narx before any). Real-time safe: no allocation.
  Kind kind() const { return kind_; }

  // NARX: fills the delays with y0 and u0; LSTM: zeroes h and c. Both zero the command integral. Real-time
  // safe: no allocation.
  void reset(const Palm& y0, const Command& u0) {
    if (kind_ == Kind::lstm)
      lstm_.reset();
    else
      narx_.reset(y0, u0);
  }
  // Closed-loop prediction of y(t+1) from u(t). Real-time safe: no allocation.
  Palm step(const Command& u) { return kind_ == Kind::lstm ? lstm_.step(u) : narx_.step(u); }
  // With the measured palm at the start of the tick (NARX series-parallel; the LSTM has no output feedback
  // and ignores it). Real-time safe: no allocation.
  Palm step(const Command& u, const Palm& y_now) {
    return kind_ == Kind::lstm ? lstm_.step(u) : narx_.step(u, y_now);
  }

  // The model's input Jacobian at its current state, by finite differences over copies of the bound kernel
  // (its own state does not change): the palm after the `upcoming` commands, closed loop, and again with
  // joint j's command raised by `delta` in every one of them, for each joint with probe[j];
  // jacobian[a][j] = (y_j[a] - y[a]) / (delta * upcoming.size() * dt_s). Columns of joints not probed are
  // zero. Holding the change over several steps measures what a sustained command change does to the palm,
  // the boards' velocity ramp and the joints' lag included, rather than one step's share of it. Returns false
  // (and zeroes `jacobian`) when no model is bound, upcoming is empty, delta or dt_s is not positive, or a
  // result is not finite. Costs (1 + probed joints) x upcoming.size() kernel steps. Real-time safe: no
  // allocation (the copies are on the stack: at most 6 KB).
  bool jacobian(std::span<const Command> upcoming, const std::array<bool, kInputs>& probe, double delta,
                double dt_s, PalmJacobian& jacobian) const {
    for (auto& row : jacobian) row.fill(0.0);
    if (upcoming.empty() || !(delta > 0) || !(dt_s > 0)) return false;
    if (kind_ == Kind::lstm) return jacobian_of(lstm_, upcoming, probe, delta, dt_s, jacobian);
    return jacobian_of(narx_, upcoming, probe, delta, dt_s, jacobian);
  }

 private:
  template <typename Kernel>
  static bool jacobian_of(const Kernel& bound, std::span<const Command> upcoming,
                          const std::array<bool, kInputs>& probe, double delta, double dt_s,
                          PalmJacobian& jacobian) {
    if (!bound.configured()) return false;
    Kernel run = bound;
    Palm nominal{};
    for (const Command& u : upcoming) nominal = run.step(u);
    const double per = 1.0 / (delta * static_cast<double>(upcoming.size()) * dt_s);
    bool finite = true;
    for (int j = 0; j < kInputs; ++j) {
      if (!probe[j]) continue;
      run = bound;
      Palm y{};
      for (const Command& u : upcoming) {
        Command v = u;
        v[j] += delta;
        y = run.step(v);
      }
      for (int a = 0; a < kOutputs; ++a) {
        jacobian[a][j] = (y[a] - nominal[a]) * per;
        finite = finite && std::isfinite(jacobian[a][j]);
      }
    }
    if (!finite)
      for (auto& row : jacobian) row.fill(0.0);
    return finite;
  }

  Kind kind_ = Kind::narx;
  NarxKernel<> narx_;
  LstmKernel<> lstm_;
};

}  // namespace lancio::model
