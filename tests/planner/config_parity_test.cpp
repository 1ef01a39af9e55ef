// lancio-rt and the planner read lancio-rt's configuration file the same way: for every file of the shared
// table (tests/common/config_cases.hpp) `lancio-rt --config FILE --check-config` and
// planner::limits_from_config both refuse it naming the same key, or both accept it.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <string>

#include "../common/config_cases.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner {
namespace {

struct RtRun {
  int exit_code = -1;
  std::string output;
};

// lancio-rt --config PATH --check-config, stdout and stderr together.
RtRun check_config(const std::string& path) {
  const std::string cmd =
      std::string("'") + LANCIO_RT_BINARY + "' --config '" + path + "' --check-config 2>&1";
  RtRun r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 512> buf{};
  while (std::fgets(buf.data(), buf.size(), p)) r.output += buf.data();
  const int status = ::pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// "FILE: KEY: reason": the text after the file names the key first (or, for the file itself, nothing).
bool names_key(const std::string& message, const std::string& path, const std::string& key) {
  const auto at = message.find(path + ": ");
  if (at == std::string::npos) return false;
  return key.empty() || message.compare(at + path.size() + 2, key.size() + 1, key + ":") == 0;
}

TEST(ConfigParity, BothRefuseEachBadFileNamingTheSameKey) {
  test::ConfigDir dir("parity-refused");
  for (const auto& c : test::refused_configs()) {
    SCOPED_TRACE(c.name);
    const std::string path = dir.write(c.name, c.text);
    const RtRun rt = check_config(path);
    EXPECT_EQ(rt.exit_code, 1) << rt.output;
    EXPECT_TRUE(names_key(rt.output, path, c.key)) << "lancio-rt: " << rt.output;
    try {
      (void)limits_from_config(path);
      ADD_FAILURE() << "the planner accepted " << c.name;
    } catch (const PlanRefused& e) {
      EXPECT_TRUE(names_key(e.what(), path, c.key)) << "planner: " << e.what();
    }
  }
}

TEST(ConfigParity, BothAcceptTheGoodFiles) {
  test::ConfigDir dir("parity-accepted");
  for (const auto& c : test::accepted_configs()) {
    SCOPED_TRACE(c.name);
    const std::string path = dir.write(c.name, c.text);
    const RtRun rt = check_config(path);
    EXPECT_EQ(rt.exit_code, 0) << rt.output;
    EXPECT_NO_THROW((void)limits_from_config(path));
  }
  const RtRun example = check_config(LANCIO_EXAMPLE_CONFIG);
  EXPECT_EQ(example.exit_code, 0) << example.output;
  EXPECT_NO_THROW((void)limits_from_config(LANCIO_EXAMPLE_CONFIG));
}

}  // namespace
}  // namespace lancio::planner
