#pragma once
// NARX forward model on the host (issue 4): y(t+1) = W2 tanh(W1 r(t) + b1) + b2, with the regressor and the
// normalisation exactly as common/include/lancio/common/model.hpp documents, parameters in the model format's
// layout, so a NarxNet and the firmware's NarxKernel compute the same numbers.
//
// Conventions (shared with lancio-rt, which resets its predictor with the setup palm and a zero command):
//   * before a rollout's first step the arm is at rest: y(-i) = y(0) and u(-i) = u_rest (0 by default);
//   * step k applies u(k) and predicts y(k+1) (dataset.hpp: steps[k+1].palm);
//   * everything inside is normalised: x_n = (x - offset) / scale per channel.
//
// Training (train_narx):
//   1. open loop (series-parallel): measured outputs in the regressor, Levenberg-Marquardt on the one-step
//      squared error in normalised units. J^T J and J^T e are accumulated in chunks of rows (never the whole
//      Jacobian), per thread over a fixed partition of the samples, and summed in partition order, so the
//      result depends only on the seed and the thread count. Damping mu: x0.1 on success, x10 on failure
//      (MATLAB trainlm's defaults), early stopping on validation trials (patience).
//   2. closed loop (parallel): the model's own predictions fed back over windows of `cl_horizon` steps (from
//      each trial start with the rest history, and from every cl_stride steps later with the measured history
//      as the initial delay lines). Also Levenberg-Marquardt: the Jacobian of each window's multi-step outputs
//      w.r.t. the weights is propagated forward through the output feedback (real-time recurrent learning;
//      cheap for a NARX because only 3*ny values feed back). BPTT (rollout_backward) gives the same gradient
//      and is what the planner uses for d loss / d commands.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "lancio/common/model.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::narx {

using Vec3 = std::array<double, 3>;
using Vec7 = robot::PerArmJoint<double>;

class NarxNet {
 public:
  NarxNet() = default;
  NarxNet(int hidden, int ny, int nu);  // zero weights, identity normalisation

  // From / to the model format (common/model.hpp). from_model throws std::invalid_argument unless it is a NARX.
  static NarxNet from_model(const model::Model& m);
  void to_model(model::Model& out, std::uint32_t dt_us = 10000) const;
  std::unique_ptr<model::Model> to_model_ptr(std::uint32_t dt_us = 10000) const;

  int hidden() const { return hidden_; }
  int ny() const { return ny_; }
  int nu() const { return nu_; }
  int regressors() const { return 3 * ny_ + 7 * nu_; }
  int parameter_count() const { return static_cast<int>(theta_.size()); }

  // Parameters in the model format's layout (W1 row-major, b1, W2 row-major, b2).
  Eigen::VectorXd& parameters() { return theta_; }
  const Eigen::VectorXd& parameters() const { return theta_; }
  model::Normalisation<robot::kArmJoints> input_norm;
  model::Normalisation<3> output_norm;

  // Seeded initialisation: W1 ~ U(-1,1)/sqrt(R) scaled per Nguyen-Widrow, b1 spread, W2 ~ U(-1,1)/sqrt(H), b2 0.
  void initialise(std::uint64_t seed);
  // Normalisation from data: mean and standard deviation per channel (scale 1 if a channel is constant).
  void set_normalisation(const std::vector<dataset::Trial>& trials);

  // Normalised forward pass: y_n(t+1) from a normalised regressor. `act` (optional) gets tanh(W1 r + b1).
  Eigen::Vector3d forward(const Eigen::Ref<const Eigen::VectorXd>& r, Eigen::VectorXd* act = nullptr) const;
  // d y_n / d theta (3 x P) at regressor r (parameter layout above).
  void jacobian_params(const Eigen::Ref<const Eigen::VectorXd>& r, Eigen::Ref<Eigen::MatrixXd> jac) const;
  // d y_n / d r (3 x R) at regressor r.
  Eigen::MatrixXd jacobian_regressor(const Eigen::Ref<const Eigen::VectorXd>& r) const;

  Eigen::Vector3d normalise_palm(const Vec3& y) const;
  Eigen::Matrix<double, robot::kArmJoints, 1> normalise_command(const Vec7& u) const;
  Vec3 denormalise_palm(const Eigen::Vector3d& yn) const;

  // The open-loop regressor that predicts trial.steps[k+1].palm (measured outputs; rest history before 0).
  Eigen::VectorXd open_loop_regressor(const dataset::Trial& trial, std::size_t k, const Vec7& u_rest = {}) const;

 private:
  int hidden_ = 0, ny_ = 0, nu_ = 0;
  Eigen::VectorXd theta_;
};

// ---- closed-loop rollouts (planner API) ------------------------------------------------------------------
// Initial state of a rollout: the ny newest outputs y(0), y(-1), ... and the nu-1 previous commands
// u(-1), u(-2), ... (physical units). rest_state() is the trial-start / plan-start state.
struct RolloutState {
  std::vector<Vec3> y_history;  // newest first, size ny
  std::vector<Vec7> u_history;  // u(-1) first, size nu-1
};
RolloutState rest_state(const NarxNet& net, const Vec3& y0, const Vec7& u_rest = {});

// A closed-loop rollout's trajectory: palm[k] = predicted y(k+1) (m) after applying u(k), k = 0..K-1, plus
// what the backward pass needs.
struct Rollout {
  std::vector<Vec3> palm;
  std::vector<Eigen::VectorXd> regressors, activations;  // per step, normalised
};
Rollout rollout(const NarxNet& net, const RolloutState& start, std::span<const Vec7> commands);

// Backpropagation through time: given dL/dpalm[k] (physical units, per step), returns dL/du(k) for every
// command (physical units) and, if theta_grad is not null, adds dL/dtheta.
std::vector<Vec7> rollout_backward(const NarxNet& net, const Rollout& r, std::span<const Vec3> dloss_dpalm,
                                   Eigen::VectorXd* theta_grad = nullptr);

// Convenience for the planner: runs K = commands.size() steps from the rest state at y0 and returns
// loss(trajectory) and, by BPTT, d loss / d u(k) for k = 0..K-1. The loss functor fills dL/dpalm (sized K).
using TrajectoryLoss = std::function<double(const std::vector<Vec3>& palm, std::vector<Vec3>& dloss_dpalm)>;
double rollout_loss_and_gradient(const NarxNet& net, const Vec3& y0, std::span<const Vec7> commands,
                                 const TrajectoryLoss& loss, std::vector<Vec7>* grad_commands,
                                 std::vector<Vec3>* trajectory = nullptr, const Vec7& u_rest = {});

// Forward-mode sensitivity of a closed-loop rollout (what closed-loop LM uses): d palm_n[k] / d theta for
// every step, stacked as a (3K x P) matrix of normalised outputs. Exposed for tests.
Eigen::MatrixXd rollout_jacobian_params(const NarxNet& net, const RolloutState& start, std::span<const Vec7> commands);

// ---- training ------------------------------------------------------------------------------------------
struct TrainOptions {
  int hidden = 20, ny = 2, nu = 2;
  int epochs = 200;            // open-loop LM epochs (max)
  int cl_epochs = 30;          // closed-loop LM epochs (max), 0 to skip
  int cl_horizon = 100;        // closed-loop window, steps
  int cl_stride = 100;         // closed-loop windows start every cl_stride steps inside a trial
  double val_ratio = 0.15;     // validation trials (by trial, seeded) for early stopping; 0: none
  int patience = 6;            // validation failures before stopping (MATLAB max_fail)
  double mu = 1e-3, mu_dec = 0.1, mu_inc = 10, mu_max = 1e10;
  double goal = 0;             // stop when the training MSE (normalised) falls below
  std::uint64_t seed = 1;
  int threads = 1;             // 0: hardware concurrency
  std::size_t max_samples = 0; // open loop: use at most this many samples per epoch (0: all), strided
  std::ostream* progress = nullptr;  // epoch, loss, ETA lines
  // Start from this model (its dimensions and normalisation; hidden/ny/nu are ignored) instead of a seeded
  // initialisation, e.g. to run only the closed-loop phase (epochs = 0) on an open-loop model.
  std::shared_ptr<const NarxNet> init;
};
struct TrainReport {
  int open_epochs = 0, closed_epochs = 0;
  double open_train_mse = 0, open_val_mse = 0;     // normalised, per output value
  double closed_train_mse = 0, closed_val_mse = 0;
  std::string stop_reason_open, stop_reason_closed;
  double seconds = 0;
};
NarxNet train_narx(const std::vector<dataset::Trial>& trials, const TrainOptions& options,
                   TrainReport* report = nullptr);

// Mean squared one-step (open-loop) error, normalised units, over every sample of the trials.
double open_loop_mse(const NarxNet& net, const std::vector<dataset::Trial>& trials);

// `lancio train narx --data D --out M [...]`. Returns the exit status.
// init_model: optional model file to start from (TrainOptions::init).
int cli_train(const std::string& data, const std::string& out_path, const TrainOptions& options, bool json,
              std::ostream& out, std::ostream& err, const std::string& init_model = {});

}  // namespace lancio::narx
