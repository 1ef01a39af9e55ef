#include "lancio/host/commands.hpp"

#include <ostream>

#include "lancio/host/exit_code.hpp"

namespace lancio::host {

const char* to_string(ExitCode code) {
  switch (code) {
    case ExitCode::ok:
      return "ok";
    case ExitCode::refused:
      return "refused";
    case ExitCode::usage:
      return "usage";
    case ExitCode::cannot_connect:
      return "cannot connect";
    case ExitCode::interrupted:
      return "interrupted";
  }
  return "unknown";
}

std::ostream& operator<<(std::ostream& os, ExitCode code) {
  return os << exit_status(code) << " (" << to_string(code) << ")";
}

CLI::App* Commands::add(CLI::App& parent, const std::string& name, const std::string& description, Run run) {
  CLI::App* sub = parent.add_subcommand(name, description);
  verbs_.emplace_back(sub, std::move(run));
  return sub;
}

CLI::App* Commands::group(CLI::App& parent, const std::string& name, const std::string& description) {
  for (CLI::App* existing : parent.get_subcommands({}))
    if (existing->get_name() == name) return existing;
  CLI::App* g = parent.add_subcommand(name, description);
  g->require_subcommand(1);
  return g;
}

const Commands::Run* Commands::selected() const {
  for (const auto& [sub, run] : verbs_)
    if (sub->parsed()) return &run;
  return nullptr;
}

}  // namespace lancio::host
