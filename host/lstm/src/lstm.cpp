// The host LSTM: forward, BPTT, parameter <-> model conversion, model files, the planner's Rollout.
#include "lancio/host/lstm.hpp"

#include <cmath>
#include <fstream>
#include <iterator>
#include <random>
#include <stdexcept>
#include <string>

namespace lancio::lstm {
namespace {

using ConstRowMap = Eigen::Map<const RowMatrix>;
using RowMap = Eigen::Map<RowMatrix>;
using ConstVecMap = Eigen::Map<const Vector>;
using VecMap = Eigen::Map<Vector>;

struct Views {
  ConstRowMap w_ih, w_hh, w_out;
  ConstVecMap b, b_out;
};
// The layout of an LSTM whose W_ih has `inputs` columns (7, or 14 with the command integral); throws if theta
// does not have its size.
model::LstmLayout layout_of(const Vector& theta, int hidden, Eigen::Index inputs) {
  if (inputs != kInputs && inputs != 2 * kInputs)
    throw std::invalid_argument("lstm: the inputs must have 7 or 14 rows");
  const model::LstmLayout l = model::lstm_layout(hidden, inputs == 2 * kInputs);
  if (theta.size() != static_cast<Eigen::Index>(l.count))
    throw std::invalid_argument("lstm: parameter vector has the wrong size for hidden " +
                                std::to_string(hidden) + " and " + std::to_string(inputs) + " inputs");
  return l;
}
Views views(const Vector& theta, int hidden, Eigen::Index inputs) {
  const model::LstmLayout l = layout_of(theta, hidden, inputs);
  const double* w = theta.data();
  const Eigen::Index h = hidden;
  return {ConstRowMap(w + l.w_ih, 4 * h, l.inputs), ConstRowMap(w + l.w_hh, 4 * h, h),
          ConstRowMap(w + l.w_out, kOutputs, h), ConstVecMap(w + l.b, 4 * h),
          ConstVecMap(w + l.b_out, kOutputs)};
}

// The same sigmoid as model::LstmKernel (scalar std::exp), so host and firmware agree to rounding.
inline double sigmoid(double z) {
  return 1.0 / (1.0 + std::exp(-z));
}

double uniform01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

}  // namespace

Vector init_parameters(int hidden, std::uint64_t seed, bool command_integral) {
  if (hidden <= 0) throw std::invalid_argument("lstm: hidden must be positive");
  const model::LstmLayout l = model::lstm_layout(hidden, command_integral);
  std::mt19937_64 rng(seed);
  const double k = 1.0 / std::sqrt(static_cast<double>(hidden));
  Vector theta(static_cast<Eigen::Index>(l.count));
  for (Eigen::Index i = 0; i < theta.size(); ++i) {
    const auto u = static_cast<std::size_t>(i);
    double v = (2.0 * uniform01(rng) - 1.0) * k;
    if (u >= l.b && u < l.w_out) v += (2.0 * uniform01(rng) - 1.0) * k;  // bias_ih + bias_hh
    theta[i] = v;
  }
  return theta;
}

void forward(const Vector& theta, int hidden, const Eigen::Ref<const Matrix>& x, const Vector& h0,
             const Vector& c0, Tape& tape, Matrix& y) {
  const Views w = views(theta, hidden, x.rows());
  const Eigen::Index n = hidden, T = x.cols();
  tape.hidden = hidden;
  tape.steps = T;
  tape.x = x;
  tape.gates.resize(4 * n, T);
  tape.c.resize(n, T + 1);
  tape.h.resize(n, T + 1);
  tape.tanh_c.resize(n, T);
  tape.c.col(0) = c0;
  tape.h.col(0) = h0;
  // The input contribution of every step at once (the same sum order per element as the kernel: W_ih u,
  // then + W_hh h, then + b).
  tape.gates.noalias() = w.w_ih * x;
  Vector z(4 * n);
  for (Eigen::Index k = 0; k < T; ++k) {
    z = tape.gates.col(k);
    z.noalias() += w.w_hh * tape.h.col(k);
    z += w.b;
    double* g = tape.gates.col(k).data();
    const double* c_prev = tape.c.col(k).data();
    double* c = tape.c.col(k + 1).data();
    double* tc = tape.tanh_c.col(k).data();
    double* h = tape.h.col(k + 1).data();
    for (Eigen::Index j = 0; j < n; ++j) {
      const double i = sigmoid(z[j]);
      const double f = sigmoid(z[n + j]);
      const double gg = std::tanh(z[2 * n + j]);
      const double o = sigmoid(z[3 * n + j]);
      g[j] = i;
      g[n + j] = f;
      g[2 * n + j] = gg;
      g[3 * n + j] = o;
      c[j] = f * c_prev[j] + i * gg;
      tc[j] = std::tanh(c[j]);
      h[j] = o * tc[j];
    }
  }
  y.resize(kOutputs, T);
  y.noalias() = w.w_out * tape.h.rightCols(T);
  y.colwise() += w.b_out;
}

void backward(const Vector& theta, const Tape& tape, const Eigen::Ref<const Matrix>& dy, const Vector& dh_T,
              const Vector& dc_T, Vector& dtheta, Matrix* dx, Vector* dh0, Vector* dc0) {
  const int hidden = tape.hidden;
  const Views w = views(theta, hidden, tape.x.rows());
  const model::LstmLayout l = layout_of(theta, hidden, tape.x.rows());
  const Eigen::Index n = hidden, T = tape.steps;
  if (dtheta.size() != theta.size()) dtheta = Vector::Zero(theta.size());
  double* d = dtheta.data();
  RowMap d_w_ih(d + l.w_ih, 4 * n, l.inputs), d_w_hh(d + l.w_hh, 4 * n, n), d_w_out(d + l.w_out, kOutputs, n);
  VecMap d_b(d + l.b, 4 * n), d_b_out(d + l.b_out, kOutputs);

  d_w_out.noalias() += dy * tape.h.rightCols(T).transpose();
  d_b_out += dy.rowwise().sum();
  Matrix dH(n, T);
  dH.noalias() = w.w_out.transpose() * dy;

  Matrix dZ(4 * n, T);
  Vector dh_next = dh_T, dc_next = dc_T, dh(n);
  for (Eigen::Index k = T - 1; k >= 0; --k) {
    dh = dH.col(k) + dh_next;
    const double* g = tape.gates.col(k).data();
    const double* c_prev = tape.c.col(k).data();
    const double* tc = tape.tanh_c.col(k).data();
    double* dz = dZ.col(k).data();
    for (Eigen::Index j = 0; j < n; ++j) {
      const double i = g[j], f = g[n + j], gg = g[2 * n + j], o = g[3 * n + j];
      const double dc = dh[j] * o * (1.0 - tc[j] * tc[j]) + dc_next[j];
      dz[j] = dc * gg * i * (1.0 - i);
      dz[n + j] = dc * c_prev[j] * f * (1.0 - f);
      dz[2 * n + j] = dc * i * (1.0 - gg * gg);
      dz[3 * n + j] = dh[j] * tc[j] * o * (1.0 - o);
      dc_next[j] = dc * f;
    }
    dh_next.noalias() = w.w_hh.transpose() * dZ.col(k);
  }
  d_w_ih.noalias() += dZ * tape.x.transpose();
  d_w_hh.noalias() += dZ * tape.h.leftCols(T).transpose();
  d_b += dZ.rowwise().sum();
  if (dx) {
    dx->resize(l.inputs, T);
    dx->noalias() = w.w_ih.transpose() * dZ;
  }
  if (dh0) *dh0 = dh_next;
  if (dc0) *dc0 = dc_next;
}

std::unique_ptr<model::Model> to_model(const Vector& theta, int hidden, const Normalisation& norm,
                                       std::uint32_t dt_us) {
  if (hidden <= 0 || hidden > model::kMaxLstmHidden)
    throw std::invalid_argument("lstm: hidden " + std::to_string(hidden) + " outside 1.." +
                                std::to_string(model::kMaxLstmHidden));
  if (theta.size() != parameter_count(hidden, norm.command_integral))
    throw std::invalid_argument("lstm: parameter vector has the wrong size for hidden " +
                                std::to_string(hidden) +
                                (norm.command_integral ? " with the command integral" : ""));
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::lstm;
  m->hidden = static_cast<std::uint16_t>(hidden);
  m->output_delays = 0;
  m->input_delays = 0;
  m->dt_us = dt_us;
  m->input_norm = norm.input;
  m->output_norm = norm.output;
  m->command_integral = norm.command_integral;
  if (norm.command_integral) m->integral_norm = norm.integral;
  for (Eigen::Index i = 0; i < theta.size(); ++i) m->weights[static_cast<std::size_t>(i)] = theta[i];
  return m;
}

Vector parameters_of(const model::Model& m) {
  if (m.kind != model::Kind::lstm) throw std::invalid_argument("lstm: the model is not an LSTM");
  const auto count = static_cast<Eigen::Index>(m.weight_count());
  return ConstVecMap(m.weights.data(), count);
}

Normalisation normalisation_of(const model::Model& m) {
  Normalisation n{m.input_norm, m.output_norm, m.command_integral, {}};
  if (m.command_integral) n.integral = m.integral_norm;
  return n;
}

Matrix normalised_inputs(const Eigen::Ref<const Matrix>& u, const Normalisation& norm, double dt_s) {
  if (u.rows() != kInputs) throw std::invalid_argument("lstm: commands must have 7 rows");
  const Eigen::Index N = u.cols();
  Matrix x(norm.command_integral ? 2 * kInputs : kInputs, N);
  for (int j = 0; j < kInputs; ++j) {
    const auto c = static_cast<std::size_t>(j);
    x.row(j) = (u.row(j).array() - norm.input.offset[c]) / norm.input.scale[c];
    if (!norm.command_integral) continue;
    double sum = 0;  // accumulated as LstmKernel::step does, so the two agree to rounding
    for (Eigen::Index k = 0; k < N; ++k) {
      sum += u(j, k) * dt_s;
      x(kInputs + j, k) = (sum - norm.integral.offset[c]) / norm.integral.scale[c];
    }
  }
  return x;
}

void save_model(const std::filesystem::path& path, const model::Model& m) {
  model::ModelError e;
  if (!model::check(m, e))
    throw std::runtime_error("model: " + std::string(e.field) + " " + std::string(e.reason));
  std::vector<std::uint8_t> bytes(model::serialized_size(m));
  if (model::serialize(m, bytes) != bytes.size()) throw std::runtime_error("model: cannot serialize");
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw std::runtime_error("cannot write " + tmp.string());
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    if (!f) throw std::runtime_error("cannot write " + tmp.string());
  }
  std::filesystem::rename(tmp, path);
}

std::unique_ptr<model::Model> load_model(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot read " + path.string());
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(f)),
                                        std::istreambuf_iterator<char>());
  auto m = std::make_unique<model::Model>();
  model::ModelError e;
  if (!model::parse(bytes, *m, e))
    throw std::runtime_error(path.string() + ": " + std::string(e.field) + " " + std::string(e.reason));
  return m;
}

Rollout::Rollout(const model::Model& m) {
  model::ModelError e;
  if (!model::check(m, e))
    throw std::invalid_argument("lstm: invalid model: " + std::string(e.field) + " " + std::string(e.reason));
  if (m.kind != model::Kind::lstm) throw std::invalid_argument("lstm: the model is not an LSTM");
  hidden_ = m.hidden;
  dt_s_ = static_cast<double>(m.dt_us) * 1e-6;
  theta_ = parameters_of(m);
  norm_ = normalisation_of(m);
}

RowMatrix Rollout::forward(const Eigen::Ref<const RowMatrix>& U) {
  if (U.cols() != kInputs) throw std::invalid_argument("lstm: commands must have 7 columns");
  const Eigen::Index K = U.rows();
  const Matrix x = normalised_inputs(U.transpose(), norm_, dt_s_);
  const Vector zero = Vector::Zero(hidden_);
  Matrix yn;
  lstm::forward(theta_, hidden_, x, zero, zero, tape_, yn);
  RowMatrix Y(K, kOutputs);
  for (Eigen::Index k = 0; k < K; ++k)
    for (int a = 0; a < kOutputs; ++a) Y(k, a) = yn(a, k) * norm_.output.scale[a] + norm_.output.offset[a];
  return Y;
}

RowMatrix Rollout::command_gradient(const Eigen::Ref<const RowMatrix>& dL_dY) const {
  const Eigen::Index K = tape_.steps;
  if (dL_dY.rows() != K || dL_dY.cols() != kOutputs)
    throw std::invalid_argument("lstm: dL/dY must be K x 3 for the last forward()");
  Matrix dyn(kOutputs, K);
  for (Eigen::Index k = 0; k < K; ++k)
    for (int a = 0; a < kOutputs; ++a) dyn(a, k) = dL_dY(k, a) * norm_.output.scale[a];
  const Vector zero = Vector::Zero(hidden_);
  Vector dtheta = Vector::Zero(theta_.size());
  Matrix dx;
  backward(theta_, tape_, dyn, zero, zero, dtheta, &dx);
  RowMatrix dU(K, kInputs);
  for (Eigen::Index k = 0; k < K; ++k)
    for (int j = 0; j < kInputs; ++j) dU(k, j) = dx(j, k) / norm_.input.scale[j];
  if (norm_.command_integral) {
    // s(t) = sum_{k<=t} u(k) dt: u(k) reaches every later s(t), so dL/du(k) gains dt / scale * sum_{t>=k}
    // dL/ds_n(t), a suffix sum.
    for (int j = 0; j < kInputs; ++j) {
      double suffix = 0;
      for (Eigen::Index k = K - 1; k >= 0; --k) {
        suffix += dx(kInputs + j, k);
        dU(k, j) += suffix * dt_s_ / norm_.integral.scale[j];
      }
    }
  }
  return dU;
}

double Rollout::loss_and_gradient(const Eigen::Ref<const RowMatrix>& U, const TrajectoryLoss& loss,
                                  RowMatrix* dL_dU, RowMatrix* Y) {
  const RowMatrix y = forward(U);
  RowMatrix dy = RowMatrix::Zero(y.rows(), kOutputs);
  const double l = loss(y, dy);
  if (dL_dU) *dL_dU = command_gradient(dy);
  if (Y) *Y = y;
  return l;
}

Vector Rollout::parameter_gradient(const Eigen::Ref<const RowMatrix>& dL_dY) const {
  const Eigen::Index K = tape_.steps;
  if (dL_dY.rows() != K || dL_dY.cols() != kOutputs)
    throw std::invalid_argument("lstm: dL/dY must be K x 3 for the last forward()");
  Matrix dyn(kOutputs, K);
  for (Eigen::Index k = 0; k < K; ++k)
    for (int a = 0; a < kOutputs; ++a) dyn(a, k) = dL_dY(k, a) * norm_.output.scale[a];
  const Vector zero = Vector::Zero(hidden_);
  Vector dtheta = Vector::Zero(theta_.size());
  backward(theta_, tape_, dyn, zero, zero, dtheta);
  return dtheta;
}

}  // namespace lancio::lstm
