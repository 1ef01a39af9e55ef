#pragma once
// The learning verbs of `lancio` (dataset, train narx, eval); host/cli adds them with add_learning():
//   lancio dataset info FILE [--json]
//   lancio dataset repair FILE
//   lancio dataset merge A B [...] --out C
//   lancio dataset export-csv FILE --out CSV
//   lancio dataset split FILE --train A --test B [--ratio 0.7] [--seed N]
//   lancio train narx --data D --out M [--hidden 20 --ny 2 --nu 2 --epochs 200 --cl-epochs 30 --cl-horizon
//   100
//                     --cl-stride 100 --val-ratio 0.15 --max-samples 0 --seed 1 --threads 0 --init M]
//                     [--json]
//   lancio eval --model M --data D [--json] [--plot-trials 1,2 --plot-dir DIR]
// `--json` is the CLI's global flag (the app falls through to it). Exit status ok, refused (bad input /
// failure).
#include <CLI/CLI.hpp>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "lancio/host/commands.hpp"
#include "lancio/host/narx.hpp"
#include "lancio/host/narx_train.hpp"

namespace lancio::host {

// The options of those verbs, as parsed.
struct LearningArgs {
  std::vector<std::string> merge_inputs;
  std::string merge_out;
  std::string file, csv, train_path, test_path, data, out, model, plot_dir, init;
  double ratio = 0.7;
  std::uint64_t seed = 1;
  bool allow_skipped = false;
  narx::TrainOptions train_options;
  std::vector<std::uint32_t> plot_trials;
};

// Adds the verbs (options bound to args, which must outlive the parse and the run) to commands; `train` is a
// group other model kinds add to (host/lstm: `train lstm`).
void add_learning(Commands& commands, LearningArgs& args);

}  // namespace lancio::host
