#pragma once
// Training of the host LSTM (docs/design.md "LSTM"; thesis 4.3): Adam with L2 weight decay (PyTorch
// torch.optim.Adam semantics, the thesis's "wd is the L2 regularization": g += wd * theta before the moments;
// biases included), truncated BPTT over windows of 8/16/32 steps, early stopping with patience on a
// held-out split of whole trials, restoring the best weights.
//
// State across windows: by default (StateMode::carry) each trial is run from h = c = 0 at its first step and
// the state is carried from one window to the next (gradients are truncated at the window boundary, the
// state is not), so the network learns exactly what the firmware runs: a free run from the setup posture
// with zero state over the whole trial. StateMode::reset (the thesis's retain_hidden = False) restarts every
// window from zero state; it cannot know where in the trial a window starts, so its free run from the
// setup posture is poor for velocity commands (the palm is an integral of the commands). Validation is
// always the free run of each whole held-out trial from zero state (what the planner and firmware do).
//
// Loss: mean squared error of the normalised palm (per coordinate (y - mean) / std of the training split).
// Mini-batches: `batch` trials advance window by window in lockstep; one Adam step per window of the batch.
//
// Determinism: the result depends only on the data, the options and the seed, NOT on `threads`: per-trial
// gradients and losses are computed in parallel into per-trial slots and reduced in trial order.
// Host only (allocates, spawns threads).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "lancio/host/lstm.hpp"

namespace lancio::dataset {
struct Trial;
}

namespace lancio::lstm {

// One trial as (input, target) pairs in physical units: column k of u (7 x N) is u(k), column k of y (3 x N)
// the palm it leads to, y(k+1).
struct Sequence {
  Matrix u;  // kInputs x N, deg/s or Nm
  Matrix y;  // kOutputs x N, m
};

// A dataset trial of N steps -> a Sequence of N-1 pairs (u(0..N-2) -> palm(1..N-1)). Trials with fewer
// than 2 steps give an empty sequence (and are skipped by training).
Sequence sequence_of(const dataset::Trial& trial);
std::vector<Sequence> sequences_of(const std::vector<dataset::Trial>& trials);

// Mean and standard deviation per channel over every step of the given sequences (the training split), and
// with command_integral those of the command integrals s(k) (sum over each sequence from its start, step
// dt_s). A channel with std < 1e-9 (constant) gets scale 1.
Normalisation fit_normalisation(const std::vector<Sequence>& train, bool command_integral = false,
                                double dt_s = 0.01);

enum class StateMode { carry, reset };

struct TrainOptions {
  int hidden = 41;
  double lr = 0.004428;
  double beta1 = 0.8262;
  double beta2 = 0.9662;
  double eps = 1e-8;
  double weight_decay = 2.746e-8;  // L2 (coupled), as torch.optim.Adam(weight_decay=...)
  int window = 32;                 // truncated-BPTT window, steps (thesis: 8, 16 or 32)
  int batch = 1;                   // trials per Adam step (thesis: 1)
  StateMode state = StateMode::carry;
  int patience = 20;  // epochs without a better validation loss before stopping
  int max_epochs = 1000;
  double clip = 0;         // gradient-norm clipping (0: none, as in the thesis)
  std::uint64_t seed = 1;  // initialisation and trial order
  int threads = 1;         // worker threads (results do not depend on it)
  std::uint32_t dt_us = 10000;
  // The network also takes the command integral s(t) = sum_{i<=t} u(i) dt as input (model.hpp "Command
  // integral"): it then need not integrate the velocity commands in its state to know where the arm is.
  bool command_integral = false;
};

struct EpochReport {
  int epoch = 0;  // 1-based
  int max_epochs = 0;
  double train_loss = 0;  // mean over the epoch's windows (while the weights change)
  double val_loss = 0;    // free run of the held-out trials, normalised MSE
  double best_val_loss = 0;
  int best_epoch = 0;
  double seconds = 0;       // this epoch
  double elapsed = 0;       // since the start
  double eta_patience = 0;  // s until patience would stop the run if nothing improves
  double eta_max = 0;       // s until max_epochs
};

struct TrainResult {
  Vector theta;  // the best epoch's parameters (restored)
  int hidden = 0;
  std::uint32_t dt_us = 10000;
  Normalisation norm;
  int best_epoch = 0;  // 1-based; 0 if no epoch ran
  int epochs = 0;      // epochs run
  double best_val_loss = 0;
  double train_loss_at_best = 0;
  std::string stop_reason;  // "patience", "max-epochs", "diverged"
  double seconds = 0;
  std::vector<EpochReport> history;
  std::unique_ptr<model::Model> model() const;  // the best weights as a model file
};

// Trains on `train`, early-stops on `val` (both non-empty). `progress` (optional) is called after every
// epoch from the calling thread. Throws std::invalid_argument on bad options or empty data.
TrainResult train(const std::vector<Sequence>& train, const std::vector<Sequence>& val,
                  const TrainOptions& options, const std::function<void(const EpochReport&)>& progress = {});

// Free-run metrics of parameters on sequences (each from zero state): the normalised MSE (the training's
// validation loss), and in physical units the RMS and mean Euclidean palm error (m) over every step and the
// mean error at the last step of each sequence. `threads` only parallelises (results do not depend on it).
struct FreeRunMetrics {
  double loss = 0;
  double rmse_m = 0;
  double mean_error_m = 0;
  double final_error_m = 0;
  std::size_t steps = 0;
};
FreeRunMetrics evaluate(const Vector& theta, int hidden, const Normalisation& norm,
                        const std::vector<Sequence>& seqs, int threads = 1, double dt_s = 0.01);
FreeRunMetrics evaluate(const model::Model& m, const std::vector<Sequence>& seqs, int threads = 1);

// One-line progress text for an epoch report (what `lancio train lstm` prints).
std::string format_progress(const EpochReport& r);

}  // namespace lancio::lstm
