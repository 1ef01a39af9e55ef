#pragma once
// Model selection by random search (thesis 4.3): `lancio select narx|lstm --data D --trials N
// --repeat R --jobs J [--seed S] [--out BEST]`.
//
// Ranges (thesis 4.3, 'rnn_ml_adam.search_holdout'):
//   LSTM: lr 1e-4..1e-2 log-uniform, hidden 30..90 (integer, uniform), beta1 0.7..1 (uniform, capped at
//   0.999:
//         beta1 = 1 stops Adam), beta2 0.9..0.98, weight decay 1e-8..1e-5 log-uniform, window 8/16/32;
//         eps 1e-8, patience 20, max epochs 1000, batch 1.
//   NARX: the thesis tuned it by hand (hidden size and tapped delays); we sample hidden 5..40, ny 1..4,
//         nu 1..4 and train with the NARX Levenberg-Marquardt trainer (host/narx) at its defaults.
// Protocol: one seeded split of whole trials, `ratio` (0.7) to training and the rest held out. Each
// configuration is trained `repeat` times with different seeds; the LSTM early-stops on the held-out trials
// (as the thesis's holdout search), NARX on its own validation share of the training trials. Every run is
// scored on the held-out trials by a free run from the trial start (zero state for the LSTM, the rest
// state at the setup palm for NARX): the normalised MSE ("val loss", the model's own output normalisation)
// and the palm RMSE in mm. The leaderboard ranks configurations by mean val loss; the best model is the best
// run of the best configuration.
// Determinism: configurations and run seeds depend only on --seed; each run trains single-threaded, so the
// leaderboard and the best model are identical for any --jobs and any number of MPI ranks.
// Journal (--journal FILE): every finished run is appended to FILE as it ends (with its model), so a crash
// loses none; --resume reads FILE and trains only the runs it does not hold (src/journal.hpp). MPI: under
// mpirun (or srun), rank 0 hands out the runs one at a time to whichever rank's thread is idle (its own
// threads too), gathers the results and writes the outputs; the other ranks only train (src/workers.hpp). A
// rank that dies ends the whole run; the journal keeps what rank 0 had gathered.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lancio/common/model.hpp"
#include "lancio/host/commands.hpp"

namespace lancio::dataset {
struct Trial;
}

namespace lancio::select {

namespace detail {
class Ranks;
}

enum class Kind { lstm, narx };

struct Config {
  Kind kind = Kind::lstm;
  int hidden = 41;
  // LSTM
  double lr = 0.004428, beta1 = 0.8262, beta2 = 0.9662, weight_decay = 2.746e-8;
  int window = 16;
  // NARX
  int ny = 2, nu = 2;
};

// `n` configurations drawn from the ranges above with std::mt19937_64(seed) (own arithmetic: identical on
// every standard library).
std::vector<Config> sample_configs(Kind kind, int n, std::uint64_t seed);
std::string describe(const Config& c);
nlohmann::json to_json(const Config& c);

// Whether this build has the NARX trainer (host/narx) linked in.
bool narx_available();

struct Run {
  std::uint64_t seed = 0;
  double val_loss = 0, train_loss = 0;  // normalised MSE (free run on the held-out trials; training)
  double rmse_mm = 0, mean_error_mm = 0, final_error_mm = 0;
  int epochs = 0, best_epoch = 0;
  double seconds = 0;
  std::string stop;
};

struct Entry {
  int index = 0;  // position in the sampled list
  Config config;
  std::vector<Run> runs;
  double mean_val = 0, sd_val = 0, mean_rmse_mm = 0, sd_rmse_mm = 0, mean_train = 0, mean_epochs = 0;
  int best_run = 0;  // the run with the lowest val loss
};

struct Options {
  Kind kind = Kind::lstm;
  int trials = 20;  // configurations
  int repeat = 3;
  int jobs = 1;
  std::uint64_t seed = 1;
  int max_epochs = 1000;          // LSTM; NARX: open-loop LM epochs if > 0 and set explicitly (narx_epochs)
  int patience = 20;              // LSTM
  bool command_integral = false;  // LSTM: every candidate also takes the command integral as input
  int narx_epochs = 0;            // 0: the NARX trainer's default
  double ratio = 0.7;
  std::uint64_t split_seed = 0;
  std::ostream* progress = nullptr;      // a line per finished run
  std::string journal;                   // every finished run appended here (rank 0); empty: none
  bool resume = false;                   // read `journal` first and train only the runs it does not hold
  const detail::Ranks* ranks = nullptr;  // the MPI ranks this search runs on; null: this process only
};

struct Result {
  std::vector<Entry> leaderboard;  // sorted by mean val loss, best first (non-finite last)
  std::unique_ptr<model::Model> best;
  double seconds = 0;
  std::size_t train_trials = 0, val_trials = 0;
  std::size_t resumed = 0;  // runs read back from the journal
  bool gathered = true;     // false on MPI ranks other than 0: they hold no result
  std::string warning;      // e.g. a torn journal line cut on resume
};

// Runs the search on a training and a held-out set of trials. Throws std::invalid_argument on bad options
// or empty data, std::runtime_error if NARX is asked for and not available, or if the journal cannot be
// created, read or written (or belongs to another search).
Result run(const std::vector<dataset::Trial>& train, const std::vector<dataset::Trial>& val,
           const Options& o);

nlohmann::json to_json(const Result& r, const Options& o);
std::string format_leaderboard(const Result& r);

// ---- CLI ---------------------------------------------------------------------------------------------
struct SelectArgs {
  std::string kind = "lstm";
  std::string data, out, leaderboard;
  Options options;
  bool quiet = false;
};
// Adds `select` (with every option, bound to args, which must outlive the parse and the run) to commands and
// returns it; when it is the verb given, it runs run_select(args).
CLI::App* add_select(host::Commands& commands, SelectArgs& args);
// Reads the dataset, splits it, searches, prints the leaderboard (JSON if `json`) to `out`, writes the
// leaderboard JSON to args.leaderboard and the best model to args.out if given. Progress goes to `err`.
// Under an MPI launcher it joins the ranks (rank 0 prints and writes; the others only train).
// Returns ok, refused (bad data / cannot write / NARX unavailable / a journal of another search), usage (bad
// option).
host::ExitCode run_select(const SelectArgs& args, bool json, std::ostream& out, std::ostream& err);

}  // namespace lancio::select
