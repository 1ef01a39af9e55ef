#pragma once
// The host LSTM (docs/design.md "LSTM"): an LSTM cell + a linear head to the 3 palm coordinates,
// with the same equations, weight layout and normalisation as the firmware's model::LstmKernel
// (common/include/lancio/common/{model,inference}.hpp):
//   z = W_ih u_n + W_hh h + b; i = σ(z_i), f = σ(z_f), g = tanh(z_g), o = σ(z_o);
//   c = f ⊙ c + i ⊙ g; h = o ⊙ tanh(c); y_n = W_out h + b_out;  u_n = (u - in.offset) / in.scale,
//   y = y_n * out.scale + out.offset.
// The parameters are one flat vector `theta` in the model file's layout (model::lstm_layout): W_ih, W_hh, b,
// W_out, b_out, matrices row-major, gate blocks i, f, g, o. So theta -> Model is a copy and nothing else.
//
// Time convention (the dataset's, host/dataset/include/lancio/host/dataset.hpp): the network steps once per
// command; step k consumes u(k) and outputs the prediction of y(k+1). A trial with N steps gives N-1
// (input, target) pairs: u(0..N-2) -> palm(1..N-1). Every free run starts from h = c = 0 at the trial start
// (the setup posture), as LstmKernel::reset() does on the robot.
//
// Host only (allocates). Not real-time safe.
#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <vector>

#include "lancio/common/model.hpp"

namespace lancio::lstm {

using Matrix = Eigen::MatrixXd;  // column-major; sequences are (channels x steps) inside this module
using Vector = Eigen::VectorXd;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

inline constexpr int kInputs = model::kInputs;    // 7 commands
inline constexpr int kOutputs = model::kOutputs;  // 3 palm coordinates

// Parameter count of an LSTM with `hidden` units (= model::lstm_layout(hidden, command_integral).count).
inline Eigen::Index parameter_count(int hidden, bool command_integral = false) {
  return static_cast<Eigen::Index>(model::lstm_layout(hidden, command_integral).count);
}

// PyTorch's nn.LSTM / nn.Linear initialisation: every weight uniform in [-1/sqrt(H), 1/sqrt(H)]; b is the
// sum of two such draws (bias_ih + bias_hh, as the model format stores it). Deterministic for a seed (own
// generator arithmetic, not std::uniform_real_distribution, so identical on every standard library).
Vector init_parameters(int hidden, std::uint64_t seed, bool command_integral = false);

// Everything a forward pass leaves for the backward pass over one sequence of T steps.
struct Tape {
  int hidden = 0;
  Eigen::Index steps = 0;
  Matrix x;       // I x T: the normalised inputs (I = 7, or 14 with the command integral)
  Matrix gates;   // 4H x T: activated gates i, f, g, o
  Matrix c;       // H x (T+1): c(0) = initial cell state, c(k+1) after step k
  Matrix h;       // H x (T+1): same for the hidden state
  Matrix tanh_c;  // H x T: tanh(c(k+1))
};

// Forward over normalised inputs x (I x T, I = 7 or 14: normalised_inputs) from the state (h0, c0); writes
// the tape and the normalised outputs y (kOutputs x T, column k = prediction after x.col(k)). theta's layout
// follows I. Host only.
void forward(const Vector& theta, int hidden, const Eigen::Ref<const Matrix>& x, const Vector& h0,
             const Vector& c0, Tape& tape, Matrix& y);

// Back-propagation through time over a tape: given dL/dy (kOutputs x T) and the gradient arriving at the
// final state (dh_T, dc_T; zero for a truncated window or a loss that ends here), ACCUMULATES dL/dtheta into
// dtheta (size parameter_count) and, if asked, writes dL/dx (I x T) and dL/d(h0, c0).
void backward(const Vector& theta, const Tape& tape, const Eigen::Ref<const Matrix>& dy, const Vector& dh_T,
              const Vector& dc_T, Vector& dtheta, Matrix* dx = nullptr, Vector* dh0 = nullptr,
              Vector* dc0 = nullptr);

// Input/output normalisation as the model file stores it, and whether the network also takes the command
// integral s(t) = sum_{i<=t} u(i) dt (model.hpp "Command integral") with its normalisation.
struct Normalisation {
  model::Normalisation<kInputs> input;
  model::Normalisation<kOutputs> output;
  bool command_integral = false;
  model::Normalisation<kInputs> integral;
};

// The network's inputs of a command sequence u (7 x N, physical units, column k = u(k), from the plan or
// trial start): I x N normalised, rows 0..6 the commands and, with the command integral, rows 7..13 s(k).
Matrix normalised_inputs(const Eigen::Ref<const Matrix>& u, const Normalisation& norm, double dt_s);

// theta (+ normalisation) -> a model file in memory (kind lstm), and back. to_model throws
// std::invalid_argument if hidden exceeds model::kMaxLstmHidden or theta has the wrong size.
std::unique_ptr<model::Model> to_model(const Vector& theta, int hidden, const Normalisation& norm,
                                       std::uint32_t dt_us = 10000);
Vector parameters_of(const model::Model& m);  // the first weight_count() weights
Normalisation normalisation_of(const model::Model& m);

// Model files (LNCM). save_model throws std::runtime_error if the model fails model::check or the file
// cannot be written; load_model if it cannot be read or parsed (the message names the field).
void save_model(const std::filesystem::path& path, const model::Model& m);
std::unique_ptr<model::Model> load_model(const std::filesystem::path& path);

// The planner's view (physical units): the palm trajectory of a command sequence from the setup posture
// (zero state), and by BPTT the gradient of any scalar loss of that trajectory w.r.t. every command.
// Bit-compatible in its equations with model::LstmKernel (same results to rounding, ~1e-15 relative).
class Rollout {
 public:
  // Binds an LSTM model (copied: the Rollout owns its parameters). Throws std::invalid_argument if the model
  // is not a valid LSTM.
  explicit Rollout(const model::Model& m);

  int hidden() const { return hidden_; }

  // U: K x 7, row k = u(k) (deg/s or Nm). Returns Y: K x 3, row k = the predicted palm y(k+1) (m) after u(k),
  // starting from h = c = 0. Keeps the tape for command_gradient().
  RowMatrix forward(const Eigen::Ref<const RowMatrix>& U);

  // After forward(U): dL/dY (K x 3, same rows as Y) -> dL/dU (K x 7). Any loss that is a function of the
  // trajectory (final-point error, the throw's D_k, smoothness terms on U are the caller's own business).
  RowMatrix command_gradient(const Eigen::Ref<const RowMatrix>& dL_dY) const;

  // Both in one call (the planner's objective): runs forward(U), evaluates loss(Y, dL_dY) (the functor fills
  // dL/dY, K x 3, pre-sized and zeroed) and returns the loss; writes dL/dU (K x 7) and Y if asked.
  using TrajectoryLoss = std::function<double(const RowMatrix& Y, RowMatrix& dL_dY)>;
  double loss_and_gradient(const Eigen::Ref<const RowMatrix>& U, const TrajectoryLoss& loss, RowMatrix* dL_dU,
                           RowMatrix* Y = nullptr);

  // Gradient w.r.t. the flat parameters (normalised space of the network; for tests and fine-tuning).
  Vector parameter_gradient(const Eigen::Ref<const RowMatrix>& dL_dY) const;

 private:
  int hidden_ = 0;
  double dt_s_ = 0.01;
  Vector theta_;
  Normalisation norm_;
  Tape tape_;
};

}  // namespace lancio::lstm
