#pragma once
// NARX forward model on the host: y(t+1) = W2 tanh(W1 r(t) + b1) + b2, with the regressor and the
// normalisation exactly as common/include/lancio/common/model.hpp documents, parameters in the model format's
// layout, so a NarxNet and the firmware's NarxKernel compute the same numbers. Training is in narx_train.hpp,
// `lancio train narx` in narx_cli.hpp.
//
// Conventions (shared with lancio-rt, which resets its predictor with the setup palm and a zero command):
//   * before a rollout's first step the arm is at rest: y(-i) = y(0), u(-i) = u_rest (0 by default) and the
//     command integral is 0 (the plan starts at the setup posture);
//   * step k applies u(k) and predicts y(k+1) (dataset.hpp: steps[k+1].palm);
//   * everything inside is normalised: x_n = (x - offset) / scale per channel;
//   * with the command integral, r(k) ends with s(k) = sum_{i<=k} u(i) dt (physical, then normalised).
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "lancio/common/model.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::narx {

using Vec3 = std::array<double, 3>;
using Vec7 = std::array<double, 7>;

class NarxNet {
 public:
  NarxNet() = default;
  // Zero weights, identity normalisation. command_integral adds the 7 integral regressors; dt_s is the step
  // the integral is taken with (the model's dt).
  NarxNet(int hidden, int ny, int nu, bool command_integral = false, double dt_s = 0.01);

  // From / to the model format (common/model.hpp). from_model throws std::invalid_argument unless it is a
  // NARX.
  static NarxNet from_model(const model::Model& m);
  void to_model(model::Model& out) const;
  std::unique_ptr<model::Model> to_model_ptr() const;

  int hidden() const { return hidden_; }
  int ny() const { return ny_; }
  int nu() const { return nu_; }
  bool command_integral() const { return integral_; }
  double dt_s() const { return dt_s_; }
  int regressors() const { return 3 * ny_ + 7 * nu_ + (integral_ ? 7 : 0); }
  int integral_offset() const { return 3 * ny_ + 7 * nu_; }  // first integral regressor
  int parameter_count() const { return static_cast<int>(theta_.size()); }
  model::NarxLayout layout() const { return model::narx_layout(hidden_, ny_, nu_, integral_); }

  // Parameters in the model format's layout (W1 row-major, b1, W2 row-major, b2).
  Eigen::VectorXd& parameters() { return theta_; }
  const Eigen::VectorXd& parameters() const { return theta_; }
  model::Normalisation<7> input_norm;
  model::Normalisation<3> output_norm;
  model::Normalisation<7> integral_norm;  // with the command integral

  // Seeded initialisation: W1 ~ U(-1,1)/sqrt(R) scaled per Nguyen-Widrow, b1 spread, W2 ~ U(-1,1)/sqrt(H), b2
  // 0.
  void initialise(std::uint64_t seed);
  // Normalisation from data: mean and standard deviation per channel (scale 1 if a channel is constant),
  // commands, palm and (with the command integral) the integral of every trial's commands.
  void set_normalisation(const std::vector<dataset::Trial>& trials);

  // Normalised forward pass: y_n(t+1) from a normalised regressor. `act` (optional) gets tanh(W1 r + b1).
  Eigen::Vector3d forward(const Eigen::Ref<const Eigen::VectorXd>& r, Eigen::VectorXd* act = nullptr) const;
  // d y_n / d theta (3 x P) at regressor r (parameter layout above).
  void jacobian_params(const Eigen::Ref<const Eigen::VectorXd>& r, Eigen::Ref<Eigen::MatrixXd> jac) const;
  // d y_n / d r (3 x R) at regressor r.
  Eigen::MatrixXd jacobian_regressor(const Eigen::Ref<const Eigen::VectorXd>& r) const;

  Eigen::Vector3d normalise_palm(const Vec3& y) const;
  Eigen::Matrix<double, 7, 1> normalise_command(const Vec7& u) const;
  Eigen::Matrix<double, 7, 1> normalise_integral(const Vec7& s) const;
  Vec3 denormalise_palm(const Eigen::Vector3d& yn) const;

  // The open-loop regressor that predicts trial.steps[k+1].palm (measured outputs; rest history before 0).
  Eigen::VectorXd open_loop_regressor(const dataset::Trial& trial, std::size_t k,
                                      const Vec7& u_rest = {}) const;

 private:
  int hidden_ = 0, ny_ = 0, nu_ = 0;
  bool integral_ = false;
  double dt_s_ = 0.01;
  Eigen::VectorXd theta_;
};

// ---- closed-loop rollouts (planner API) ------------------------------------------------------------------
// Initial state of a rollout: the ny newest outputs y(0), y(-1), ... and the nu-1 previous commands
// u(-1), u(-2), ... (physical units), and the integral of the commands before step 0. rest_state() is the
// trial-start / plan-start state.
struct RolloutState {
  std::vector<Vec3> y_history;  // newest first, size ny
  std::vector<Vec7> u_history;  // u(-1) first, size nu-1
  Vec7 command_integral{};      // sum_{i<0} u(i) dt (0 at a plan start)
};
RolloutState rest_state(const NarxNet& net, const Vec3& y0, const Vec7& u_rest = {});

// The regressor's delay lines during a rollout, normalised, newest first, and the command integral. One
// piece of code builds every regressor (training, rollouts, sensitivities), so they cannot disagree.
class DelayLines {
 public:
  DelayLines(const NarxNet& net, const RolloutState& start);
  // Step k begins: u(k) becomes the newest input and is added to the integral.
  void push_command(const Vec7& u);
  // The regressor r(k) of the step begun by push_command (size net.regressors()).
  void regressor(Eigen::Ref<Eigen::VectorXd> r) const;
  // Step k ends: y_n(k+1) (normalised) becomes the newest output (predicted, or measured in open loop).
  void push_output(const Eigen::Vector3d& yn);

 private:
  const NarxNet* net_;
  std::vector<Eigen::Vector3d> y_;              // y_[i] = y_n(k - i) before step k
  std::vector<Eigen::Matrix<double, 7, 1>> u_;  // after push_command: u_[j] = u_n(k - j)
  Vec7 sum_{};                                  // physical
};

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
Eigen::MatrixXd rollout_jacobian_params(const NarxNet& net, const RolloutState& start,
                                        std::span<const Vec7> commands);

}  // namespace lancio::narx
