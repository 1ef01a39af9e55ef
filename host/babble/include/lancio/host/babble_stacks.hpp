#pragma once
// `lancio babble --stacks K`: one babbling session (babble.hpp) run on K simulated stacks at once, each a
// lancio-sim + lancio-rt pair in lockstep on a bus of its own, written into the one dataset in trial order.
// Host only: allocates, throws, starts processes.
//
// Why it equals a one-stack run. Each stack's lancio-rt runs with --sim-reset: before every trial lancio-sim
// puts the arm back at its start state (SIM_RESET, lancio/common/protocol.hpp), so trial i's telemetry
// depends on its plan alone, and the plan on (seed, i) alone (babble.hpp). A trial no longer starts wherever
// the last one's setup move settled (within lancio-rt's 0.5 deg settle tolerance), which made two one-stack
// runs differ by about 0.1 deg. So K stacks, one stack, a resumed run and any split of the trials over the
// stacks give the same records, byte for byte (tests/babble/stacks.sh proves it for both regimes).
//
// The run (run_stacks):
//   1. the dataset is created (or, --resume, opened: its trials are kept and skipped, a torn tail cut);
//   2. the trials still missing are dealt round robin to the stacks (shard_trials), so the stacks move
//      through the session side by side; each stack k gets a part file DATASET.stacks/part-G-k.lncd (G: this
//      run's number) with the dataset's header, and its command runs `lancio babble --out PART --resume
//      --only-trials LIST` against a stack of its own (`lancio stack --sim-reset`, through --stack-wrapper:
//      hil/with-vcan boots a user-mode Linux guest per stack where the kernel has no CAN);
//   3. the coordinator follows the part files (dataset::DatasetFollower) and their DATASET.stacks/
//      part-G-k.lncd.throws.jsonl, and appends each finished trial to the dataset strictly in trial order
//      (OrderedMerge): trial i goes in once every trial before it is in; a throw that released the ball
//      waits for its line and both go into DATASET and DATASET.throws.jsonl, each write fsynced;
//   4. all merged: DATASET.stacks is removed. A stack that fails (exit status not 0, or its trials missing)
//      stops the others (SIGINT: they abort their plan), what is in order is merged, and the run exits 1
//      naming the stack, its status and its log (DATASET.stacks/stack-G-k.log); Ctrl-C does the same with
//      exit 130. Nothing is lost: the dataset holds every merged trial, and `--resume --stacks K` takes the
//      trials that wait in the part files (any earlier run's, any K) before it runs the rest.
// Crash-safe: the dataset only ever grows by whole records in trial order; a kill -9 of the coordinator
// leaves at most a torn last record (cut by --resume) and the part files (used by --resume).
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "lancio/host/babble.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::babble {

// "0,2,5-9" <-> indices (ascending, each once). parse refuses (std::invalid_argument, naming the item) what
// is not a number or range, an index >= trials, a descending range or a repeat.
std::vector<std::uint32_t> parse_trial_list(std::string_view text, std::uint32_t trials);
std::string format_trial_list(const std::vector<std::uint32_t>& indices);

// Stack k runs todo[j] for j % stacks == k (todo ascending): the stacks advance through the session together,
// so merging in order keeps few trials waiting. At most todo.size() shards, none empty.
std::vector<std::vector<std::uint32_t>> shard_trials(const std::vector<std::uint32_t>& todo, int stacks);

// Where the part files and the stacks' logs of DATASET go.
std::string stacks_dir(const std::string& dataset);

// Appends trials to a dataset in the order given, whatever the order they are offered in. Pure apart from
// the writes (unit-tested without a bus).
class OrderedMerge {
 public:
  // order: the indices to merge, ascending (the trials the dataset is missing). throws_path: the dataset's
  // .throws.jsonl ("" for the sinusoids regime); expects_line(i): whether trial i's throw released the ball
  // (its line must come before it is merged).
  OrderedMerge(dataset::DatasetWriter& out, std::vector<std::uint32_t> order, std::string throws_path,
               std::function<bool(std::uint32_t)> expects_line);
  // A finished trial. false (and ignored) when its index is not one still to merge or was offered already.
  bool offer(dataset::Trial trial);
  // The throws line of trial index (a JSON object and its newline). false when not expected or repeated.
  bool offer_line(std::uint32_t index, std::string line);
  // Appends (with its line) every trial that is next in order and complete; returns them in order.
  // lines_final: no more lines will come (every stack ended): a trial still without its line goes in
  // without it.
  std::vector<dataset::Trial> merge(bool lines_final = false);
  // The next index the dataset waits for (nullopt: all merged), and the trials offered but not merged yet.
  std::optional<std::uint32_t> next() const;
  std::size_t waiting() const { return trials_.size(); }
  std::size_t merged() const { return next_; }

 private:
  dataset::DatasetWriter& out_;
  std::vector<std::uint32_t> order_;
  std::size_t next_ = 0;  // order_[next_] is the next to append
  std::string throws_path_;
  std::function<bool(std::uint32_t)> expects_line_;
  std::map<std::uint32_t, dataset::Trial> trials_;
  std::map<std::uint32_t, std::string> lines_;
  std::set<std::uint32_t> lines_seen_;
};

// How the coordinator starts stack k's share.
struct StackCommand {
  std::vector<std::string> argv;                             // argv[0] is looked up in PATH
  std::vector<std::pair<std::string, std::string>> set_env;  // set in its environment
  std::vector<std::string> unset_env;                        // removed from it
  std::string describe;                                      // e.g. "stack 1 on vcan1 (hil/with-vcan)"
};

struct StacksOptions {
  SessionOptions session;  // out, generator (a new dataset's), resume, progress; the rest is the stacks'
  int stacks = 2;
  // The command of stack k: it must run `lancio babble --out part --resume --only-trials trial_list` (plus
  // the session's options) against a stack of its own and print that babble's --json summary on stdout
  // (read for the controller time); its stderr is kept in DATASET.stacks/stack-G-k.log.
  std::function<StackCommand(int k, const std::string& part, const std::string& trial_list)> command;
  double poll_s = 0.1;  // how often the part files are read
};

// Runs the session on the stacks (the top of this file). Returns as run_session: exit ok (every trial in the
// dataset, DATASET.stacks removed), refused (a stack failed: message names it), interrupted; wall_s is this
// run's, simulated_s and plan_s are the stacks' sums. Throws dataset::DatasetError (the dataset) and
// std::invalid_argument (options, --resume parameters that do not match).
SessionResult run_stacks(const StacksOptions& options, const std::function<bool()>& interrupted);

}  // namespace lancio::babble
