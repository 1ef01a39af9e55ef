#pragma once
// The learning subcommands of `lancio` (dataset, train narx, eval), as a module host/cli registers with two
// lines:
//   lancio::host::LearningCommands learning(app);            // before app.parse()
//   if (auto rc = learning.run(g.json, out, err)) return *rc; // after parsing, first thing in the dispatch
// Adds:
//   lancio dataset info FILE [--json]
//   lancio dataset export-csv FILE --out CSV
//   lancio dataset split FILE --train A --test B [--ratio 0.7] [--seed N]
//   lancio train narx --data D --out M [--hidden 20 --ny 2 --nu 2 --epochs 200 --cl-epochs 30 --cl-horizon 100
//                     --cl-stride 100 --val-ratio 0.15 --max-samples 0 --seed 1 --threads 0 --init M] [--json]
//   lancio eval --model M --data D [--json] [--plot-trials 1,2 --plot-dir DIR]
// `--json` is the CLI's global flag (the app falls through to it). Exit status 0 ok, 1 bad input / failure.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "lancio/host/narx.hpp"
#include "lancio/host/narx_train.hpp"

namespace lancio::host {

class LearningCommands {
 public:
  explicit LearningCommands(CLI::App& app);
  // After app.parse(): the exit status of the learning subcommand that was selected, or nullopt if none was.
  std::optional<int> run(bool json, std::ostream& out, std::ostream& err);
  // The `train` subcommand, so other model kinds (host/lstm: `train lstm`) register under it.
  CLI::App& train_command() { return *train_; }

 private:
  CLI::App *dataset_ = nullptr, *info_ = nullptr, *export_ = nullptr, *split_ = nullptr, *merge_ = nullptr,
           *repair_ = nullptr;
  std::vector<std::string> merge_inputs_;
  std::string merge_out_;
  CLI::App *train_ = nullptr, *train_narx_ = nullptr, *eval_ = nullptr;
  std::string file_, csv_, train_path_, test_path_, data_, out_, model_, plot_dir_, init_;
  double ratio_ = 0.7;
  std::uint64_t seed_ = 1;
  bool json_local_ = false;
  bool allow_skipped_ = false;
  narx::TrainOptions train_options_;
  std::vector<std::uint32_t> plot_trials_;
};

}  // namespace lancio::host
