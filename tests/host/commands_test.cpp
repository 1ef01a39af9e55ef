// host::Commands, the one way a module adds verbs to `lancio`, and host::ExitCode, the one set of exit codes.
#include <gtest/gtest.h>

#include <sstream>
#include <string>
#include <vector>

#include "lancio/host/commands.hpp"
#include "lancio/host/exit_code.hpp"

namespace lancio::host {
namespace {

// Parses argv (without the program name) the way cli_main does, then runs the selected verb.
ExitCode parse_and_run(CLI::App& app, const Commands& commands, std::vector<std::string> args) {
  std::vector<const char*> argv{"lancio"};
  for (const auto& a : args) argv.push_back(a.c_str());
  app.parse(static_cast<int>(argv.size()), argv.data());
  const Commands::Run* run = commands.selected();
  if (run == nullptr) return ExitCode::usage;
  std::ostringstream out, err;
  return (*run)(Context{false, out, err, {}});
}

TEST(ExitCode, TheValuesScriptsSee) {
  // The contract of `lancio` with scripts (README.md, `lancio --help`): these numbers never change.
  EXPECT_EQ(exit_status(ExitCode::ok), 0);
  EXPECT_EQ(exit_status(ExitCode::refused), 1);
  EXPECT_EQ(exit_status(ExitCode::usage), 2);
  EXPECT_EQ(exit_status(ExitCode::cannot_connect), 3);
  EXPECT_EQ(exit_status(ExitCode::interrupted), 130);
  std::ostringstream s;
  s << ExitCode::usage << "; " << ExitCode::interrupted;
  EXPECT_EQ(s.str(), "2 (usage); 130 (interrupted)");
}

TEST(Commands, RunsTheVerbGivenAndOnlyIt) {
  CLI::App app;
  app.require_subcommand(1);
  Commands commands(app);
  std::vector<std::string> ran;
  std::string file;
  CLI::App* info = commands.add(app, "info", "", [&](const Context&) {
    ran.push_back("info " + file);
    return ExitCode::ok;
  });
  info->add_option("FILE", file)->required();
  commands.add(app, "other", "", [&](const Context&) {
    ran.push_back("other");
    return ExitCode::refused;
  });
  EXPECT_EQ(parse_and_run(app, commands, {"info", "a.lncd"}), ExitCode::ok);
  EXPECT_EQ(ran, std::vector<std::string>{"info a.lncd"});
}

TEST(Commands, NestedVerbsAndAGroupTwoModulesShare) {
  CLI::App app;
  app.require_subcommand(1);
  Commands commands(app);
  // Two modules add to `train`: the second gets the group the first made, not a second `train`.
  CLI::App* train = commands.group(app, "train", "train a model");
  commands.add(*train, "narx", "", [](const Context&) { return ExitCode::ok; });
  CLI::App* again = commands.group(app, "train", "train a model");
  EXPECT_EQ(again, train);
  commands.add(*again, "lstm", "", [](const Context&) { return ExitCode::interrupted; });
  EXPECT_EQ(app.get_subcommands({}).size(), 1u);
  EXPECT_EQ(parse_and_run(app, commands, {"train", "lstm"}), ExitCode::interrupted);
}

TEST(Commands, AGroupNeedsOneOfItsVerbs) {
  CLI::App app;
  app.require_subcommand(1);
  Commands commands(app);
  CLI::App* plan = commands.group(app, "plan", "");
  commands.add(*plan, "reach", "", [](const Context&) { return ExitCode::ok; });
  EXPECT_THROW(parse_and_run(app, commands, {"plan"}), CLI::RequiredError);
  EXPECT_EQ(commands.selected(), nullptr);
}

}  // namespace
}  // namespace lancio::host
