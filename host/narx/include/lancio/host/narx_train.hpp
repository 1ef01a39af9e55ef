#pragma once
// Training of the host NARX (narx.hpp):
//   1. open loop (series-parallel): measured outputs in the regressor, Levenberg-Marquardt on the one-step
//      squared error in normalised units. J^T J and J^T e are accumulated from blocks of samples without
//      forming the Jacobian: a sample's rows of J are Kronecker products (tanh' W2 times the regressor), so
//      the W1/b1 block of J^T J is one product of the samples' pairwise terms (train.cpp). Over a fixed
//      partition of the samples (kTrainParts parts, whatever the thread count), summed in partition order, so
//      the result depends only on the data, the options and the seed, never on the number of threads. Damping
//      mu: x0.1 on success, x10 on failure (MATLAB trainlm's defaults), early stopping on validation trials
//      (patience).
//   2. closed loop (parallel): the model's own predictions fed back over windows of `cl_horizon` steps (from
//      each trial start with the rest history, and from every cl_stride steps later with the measured history
//      as the initial delay lines). Also Levenberg-Marquardt: the Jacobian of each window's multi-step
//      outputs w.r.t. the weights is propagated forward through the output feedback (real-time recurrent
//      learning; cheap for a NARX because only 3*ny values feed back). BPTT (rollout_backward) gives the same
//      gradient and is what the planner uses for d loss / d commands.
#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

#include "lancio/host/dataset.hpp"
#include "lancio/host/narx.hpp"

namespace lancio::narx {

inline constexpr int kTrainParts = 8;  // fixed work partition of every reduction (thread-count independence)

// Weights of the closed loop's difference residuals: besides each step's error e_k (normalised), velocity *
// (e_k - e_{k-1}) and acceleration * (e_k - 2 e_{k-1} + e_{k-2}) within a window. A position loss hardly sees
// the palm's acceleration (10 m/s^2 wrong over one 10 ms step is 1 mm), yet a throw's landing moves with the
// release instant by the palm's velocity plus its acceleration through the ballistics; these make the fit
// answer for both. 0: the position loss alone. The closed loop's reported and early-stopping MSE include them
// (per position value).
struct Derivatives {
  double velocity = 0, acceleration = 0;
};

struct TrainOptions {
  int hidden = 20, ny = 2, nu = 2;
  bool command_integral = false;  // the 7 command-integral regressors (model.hpp)
  int epochs = 200;               // open-loop LM epochs (max)
  int cl_epochs = 30;             // closed-loop LM epochs (max), 0 to skip
  int cl_horizon = 100;           // closed-loop window, steps
  int cl_stride = 100;            // closed-loop windows start every cl_stride steps inside a trial
  Derivatives derivatives;        // the closed loop's difference residuals (none by default)
  double val_ratio = 0.15;        // validation trials (by trial, seeded) for early stopping; 0: none
  int patience = 6;               // validation failures before stopping (MATLAB max_fail)
  double mu = 1e-3, mu_dec = 0.1, mu_inc = 10, mu_max = 1e10;
  double goal = 0;  // stop when the training MSE (normalised) falls below
  std::uint64_t seed = 1;
  int threads = 1;                   // 0: hardware concurrency (the results do not depend on it)
  std::size_t max_samples = 0;       // open loop: use at most this many samples per epoch (0: all), strided
  double dt_s = 0.01;                // the data's step (the command integral is taken with it)
  std::ostream* progress = nullptr;  // epoch, loss, ETA lines
  // Start from this model (its dimensions and normalisation; hidden/ny/nu/command_integral are ignored)
  // instead of a seeded initialisation, e.g. to run only the closed-loop phase (epochs = 0) on an open-loop
  // model.
  std::shared_ptr<const NarxNet> init;
};
struct TrainReport {
  int open_epochs = 0, closed_epochs = 0;
  double open_train_mse = 0, open_val_mse = 0;  // normalised, per output value
  double closed_train_mse = 0, closed_val_mse = 0;
  std::string stop_reason_open, stop_reason_closed;
  double seconds = 0;
};
// Throws std::invalid_argument for no training trials or bad dimensions.
NarxNet train_narx(const std::vector<dataset::Trial>& trials, const TrainOptions& options,
                   TrainReport* report = nullptr);

// The Gauss-Newton normal equations of the open-loop problem at `net` over every sample of the trials: J^T J
// (whole, symmetric), J^T e and the sum of squared errors, normalised units, J = d y_n / d theta in the
// parameter layout. What an open-loop LM epoch solves; exposed for tests.
struct NormalEquations {
  Eigen::MatrixXd jtj;
  Eigen::VectorXd jte;
  double sse = 0;
};
NormalEquations open_loop_normal_equations(const NarxNet& net, const std::vector<dataset::Trial>& trials,
                                           int threads = 1);
// The same for the closed-loop problem: the windows of `horizon` steps every `stride` steps of each trial
// (TrainOptions::cl_horizon, cl_stride), J the forward sensitivities of each window's run, with the
// difference residuals of d.
NormalEquations closed_loop_normal_equations(const NarxNet& net, const std::vector<dataset::Trial>& trials,
                                             int horizon, int stride, int threads = 1,
                                             const Derivatives& d = {});

// Mean squared one-step (open-loop) error, normalised units, over every sample of the trials.
double open_loop_mse(const NarxNet& net, const std::vector<dataset::Trial>& trials);

// `lancio train narx --data D --out M [...]`. Returns the exit status.
// init_model: optional model file to start from (TrainOptions::init).
host::ExitCode cli_train(const std::string& data, const std::string& out_path, const TrainOptions& options,
                         bool json, std::ostream& out, std::ostream& err, const std::string& init_model = {});

}  // namespace lancio::narx
