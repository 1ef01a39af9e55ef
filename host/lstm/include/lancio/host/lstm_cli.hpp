#pragma once
// `lancio train lstm --data D --out M [...]`: add_train_lstm() adds it to the CLI's verbs (host/cli).
#include <CLI/CLI.hpp>
#include <cstdint>
#include <iosfwd>
#include <string>

#include "lancio/host/commands.hpp"
#include "lancio/host/lstm_train.hpp"

namespace lancio::lstm {

struct TrainLstmArgs {
  std::string data, out;
  TrainOptions options;
  std::string state = "carry";   // carry | reset
  double ratio = 0.7;            // training share of the trials (the rest early-stops)
  std::uint64_t split_seed = 0;  // dataset::split seed (the same default as `lancio select`)
  bool quiet = false;            // no per-epoch lines
};

// Adds `train lstm` (with every option, bound to args, which must outlive the parse and the run) to commands
// and returns it; when it is the verb given, it runs run_train_lstm(args).
CLI::App* add_train_lstm(host::Commands& commands, TrainLstmArgs& args);

// Reads the dataset (kept trials), splits it by trial, trains, saves the best model to args.out and prints a
// summary (JSON if `json`) to `out`; per-epoch progress goes to `err`. Returns ok, refused (bad data / cannot
// write), usage (bad option).
host::ExitCode run_train_lstm(const TrainLstmArgs& args, bool json, std::ostream& out, std::ostream& err);

}  // namespace lancio::lstm
