#pragma once
// `lancio train lstm --data D --out M [...]`. The CLI (host/cli) adds the subcommand with
// add_train_lstm() under its `train` subcommand and, when it was given, calls run_train_lstm().
#include <CLI/CLI.hpp>
#include <cstdint>
#include <iosfwd>
#include <string>

#include "lancio/host/lstm_train.hpp"

namespace lancio::lstm {

struct TrainLstmArgs {
  std::string data, out;
  TrainOptions options;
  std::string state = "carry";  // carry | reset
  double ratio = 0.7;           // training share of the trials (the rest early-stops)
  std::uint64_t split_seed = 0; // dataset::split seed (the same default as `lancio select`)
  bool quiet = false;           // no per-epoch lines
};

// Adds `lstm` (with every option) under `parent` (the CLI's `train` subcommand) and returns it.
CLI::App* add_train_lstm(CLI::App& parent, TrainLstmArgs& args);

// Reads the dataset (kept trials), splits it by trial, trains, saves the best model to args.out and prints a
// summary (JSON if `json`) to `out`; per-epoch progress goes to `err`. Returns 0, 1 (bad data / cannot
// write), 2 (bad option).
int run_train_lstm(const TrainLstmArgs& args, bool json, std::ostream& out, std::ostream& err);

}  // namespace lancio::lstm
