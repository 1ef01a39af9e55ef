#pragma once
// How a module adds its verbs to `lancio` (exit codes: exit_code.hpp). Host only.
//
// Every verb is registered the same way, by the module that implements it:
//   void add_babble_commands(host::Commands& commands) {
//     auto args = std::make_shared<BabbleArgs>();
//     CLI::App* b = commands.add(commands.root(), "babble", "...",
//                                [args](const host::Context& c) { return run_babble(*args, c.endpoint(),
//                                ...); });
//     b->add_option(...);  // options bound to *args
//   }
// host/cli builds one Commands, calls every module's add_*_commands, parses, and runs the one verb given.
#include <CLI/CLI.hpp>

#include <functional>
#include <memory>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "lancio/host/client.hpp"
#include "lancio/host/exit_code.hpp"

namespace lancio::host {

// What a verb gets when it runs: the global options, already parsed.
struct Context {
  bool json = false;  // --json
  std::ostream& out;  // results
  std::ostream& err;  // diagnostics, progress
  // The controller the global options name (--socket, --tcp, --key, ...). Throws std::invalid_argument for a
  // bad combination (--tcp without --key): only the verbs that talk to lancio-rt call it.
  std::function<Endpoint()> endpoint;
};

// The verbs of `lancio`: CLI11 subcommands, each with the function that runs it.
class Commands {
 public:
  using Run = std::function<ExitCode(const Context&)>;

  explicit Commands(CLI::App& root) : root_(root) {}
  Commands(const Commands&) = delete;
  Commands& operator=(const Commands&) = delete;

  CLI::App& root() { return root_; }

  // A verb `name` under parent (root() or a group); `run` runs it when it is the verb on the command line.
  // Returns the subcommand, for its options.
  CLI::App* add(CLI::App& parent, const std::string& name, const std::string& description, Run run);

  // A group of verbs (`plan`, `train`, ...): exactly one of its verbs must follow. Several modules may add
  // verbs to one group: the second call with the same name returns the group the first made.
  CLI::App* group(CLI::App& parent, const std::string& name, const std::string& description);

  // After parsing: the run function of the verb given, or nullptr when none was (only groups or nothing).
  const Run* selected() const;

 private:
  CLI::App& root_;
  std::vector<std::pair<CLI::App*, Run>> verbs_;
};

}  // namespace lancio::host
