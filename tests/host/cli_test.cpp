// The `lancio` CLI in-process against a real command server and a fake loop: exit codes, JSON output, run
// with telemetry, TCP with a key and persisted sequences, plan import and inspect.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "lancio/host/cli.hpp"
#include "lancio/host/client.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/rt/command_server.hpp"
#include "test_support.hpp"

namespace lancio::test {
namespace {

struct CliResult {
  host::ExitCode code = host::ExitCode::refused;
  std::string out, err;
  nlohmann::json json() const { return nlohmann::json::parse(out); }
};

CliResult lancio(std::vector<std::string> args) {
  args.insert(args.begin(), "lancio");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  std::ostringstream out, err;
  CliResult r;
  r.code = host::cli_main(static_cast<int>(argv.size()), argv.data(), out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store = std::make_unique<rt::PlanStore>();
    mailbox = std::make_unique<rt::Mailbox>(store.get());
    config.unix_path = dir.file("rt.sock");
    config.limits = test_limits();
    plan_path = dir.file("p.plan");
    auto p = sample_plan(50);
    p->target = {0.2, 0.6, 0.3};
    write_file(plan_path, bytes_of(*p));
  }
  void start(int run_ticks = 0, bool tcp = false) {
    if (tcp) {
      config.tcp_listen = "127.0.0.1:0";
      config.key_path = write_file(dir.file("key"), test_key());
    }
    server = std::make_unique<rt::CommandServer>(config, *mailbox, *store);
    server->start();
    loop = std::make_unique<FakeLoop>(
        *mailbox, *store, [this](const rt::TelemetryRecord& r) { server->publish(std::span(&r, 1)); },
        run_ticks);
  }
  void TearDown() override {
    loop.reset();
    server.reset();
  }
  std::vector<std::string> with_socket(std::vector<std::string> args) {
    args.insert(args.begin(), {"--socket", config.unix_path});
    return args;
  }

  TempDir dir;
  rt::CommandServerConfig config;
  std::unique_ptr<rt::PlanStore> store;
  std::unique_ptr<rt::Mailbox> mailbox;
  std::unique_ptr<rt::CommandServer> server;
  std::unique_ptr<FakeLoop> loop;
  std::string plan_path;
};

TEST_F(CliTest, ExitCodes) {
  EXPECT_EQ(lancio({"--socket", dir.file("none.sock"), "status"}).code, host::ExitCode::cannot_connect);
  EXPECT_EQ(lancio({"frobnicate"}).code, host::ExitCode::usage);
  EXPECT_EQ(lancio({}).code, host::ExitCode::usage);
  EXPECT_EQ(lancio({"--tcp", "127.0.0.1:1", "status"}).code, host::ExitCode::usage);  // no key
  EXPECT_EQ(lancio({"--help"}).code, host::ExitCode::ok);
  EXPECT_EQ(lancio({"inspect", dir.file("missing")}).code, host::ExitCode::usage);
  const auto r = lancio({"--key", dir.file("missing"), "status"});
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(r.err.find("cannot open"), std::string::npos) << r.err;
}

TEST_F(CliTest, HelpListsEveryExitCode) {
  // Scripts read the codes from `lancio --help`: every one the verbs return, interrupted (babble,
  // experiments, throw jobs on SIGINT) included.
  const auto r = lancio({"--help"});
  ASSERT_EQ(r.code, host::ExitCode::ok);
  for (const auto code : {host::ExitCode::ok, host::ExitCode::refused, host::ExitCode::usage,
                          host::ExitCode::cannot_connect, host::ExitCode::interrupted}) {
    const std::string entry = std::to_string(host::exit_status(code)) + " " + host::to_string(code);
    EXPECT_NE(r.out.find(entry), std::string::npos) << entry << " missing from:\n" << r.out;
  }
}

TEST_F(CliTest, EveryModuleVerbRunsThroughTheOneRegistry) {
  // A verb of each module that registers its own (learning, LSTM training, selection, planning, babbling)
  // runs its module's code: a file that is not a dataset or model is refused there, a missing controller is
  // reported as such, and none of them ends as a usage error (no verb parsed without running).
  const auto junk = write_file(dir.file("junk.bin"), std::vector<std::uint8_t>{'n', 'o', 'p', 'e'});
  const std::vector<std::vector<std::string>> refused = {
      {"dataset", "info", junk},
      {"eval", "--model", junk, "--data", junk},
      {"train", "narx", "--data", junk, "--out", dir.file("n.lncm")},
      {"train", "lstm", "--data", junk, "--out", dir.file("l.lncm"), "--quiet"},
      {"select", "lstm", "--data", junk, "--quiet"},
      {"plan", "reach", "--model", junk, "--target", "0.1,0.5,0.3", "--out", dir.file("r.plan"), "--quiet"},
  };
  for (const auto& args : refused) {
    const auto r = lancio(args);
    EXPECT_EQ(r.code, host::ExitCode::refused) << args[0] << " " << args[1] << ": " << r.err;
  }
  const auto babble = lancio(
      {"--socket", dir.file("none.sock"), "babble", "--out", dir.file("b.lncd"), "--trials", "1", "--quiet"});
  EXPECT_EQ(babble.code, host::ExitCode::cannot_connect) << babble.err;
}

TEST_F(CliTest, UploadStatusStartJson) {
  start();
  auto r = lancio(with_socket({"--json", "upload", plan_path}));
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  auto j = r.json();
  EXPECT_EQ(j["request"], "upload");
  EXPECT_EQ(j["accepted"], true);
  EXPECT_EQ(j["code"], "accepted");
  EXPECT_EQ(j["status"]["has_plan"], true);
  EXPECT_EQ(j["status"]["plan_steps"], 50);
  EXPECT_EQ(j["status"]["plan_fingerprint"], host::hex64(host::plan_fingerprint(host::read_file(plan_path))));
  r = lancio(with_socket({"status", "--json"}));  // --json after the subcommand works too
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  j = r.json();
  EXPECT_EQ(j["status"]["state"], "ready");
  EXPECT_TRUE(j["status"]["fault"].is_null());
  EXPECT_EQ(j["status"]["measured_palm"].size(), 3u);
  r = lancio(with_socket({"start"}));
  EXPECT_EQ(r.code, host::ExitCode::ok) << r.err;
  EXPECT_NE(r.out.find("start: accepted"), std::string::npos) << r.out;
  EXPECT_EQ(lancio(with_socket({"abort"})).code, host::ExitCode::ok);
  EXPECT_EQ(lancio(with_socket({"reset"})).code, host::ExitCode::ok);
}

TEST_F(CliTest, RefusedUploadExits1WithTheReason) {
  start();
  auto p = sample_plan(30);
  p->commands[7][2] = 99.0;
  write_file(dir.file("bad.plan"), bytes_of(*p));
  const auto r = lancio(with_socket({"upload", dir.file("bad.plan")}));
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(
      r.err.find("upload: refused (invalid_plan): plan commands[7][2]: velocity above the joint's limit"),
      std::string::npos)
      << r.err;
  EXPECT_FALSE(store->has_active());
}

TEST_F(CliTest, RunWaitsPrintsTheOutcomeAndSavesTelemetry) {
  start(40);
  const auto csv = dir.file("run.csv");
  const auto r = lancio(with_socket({"--json", "run", plan_path, "--telemetry", csv, "--poll", "0.01"}));
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err << r.out;
  const auto j = r.json();
  EXPECT_EQ(j["outcome"], "done");
  EXPECT_EQ(j["steps"], 50);
  EXPECT_EQ(j["measured"], "palm");
  EXPECT_NEAR(j["error_mm"].get<double>(), 1.0, 1e-6);
  EXPECT_EQ(j["success"], true);
  EXPECT_GE(j["ticks"].get<int>(), 40);
  EXPECT_TRUE(j["fault"].is_null());
  EXPECT_GT(j["telemetry"]["records"].get<int>(), 0);
  const auto text = read_text(csv);
  EXPECT_EQ(text.rfind("tick,time_s,state,phase,fault,plan_step,flags,ball_state,cmd0,", 0), 0u)
      << text.substr(0, 100);
  EXPECT_GT(std::count(text.begin(), text.end(), '\n'), 10);
}

TEST_F(CliTest, RunWithAFaultExits1) {
  start(40);
  loop->latch_fault();
  const auto r = lancio(with_socket({"run", plan_path}));
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(r.err.find("fault latched"), std::string::npos) << r.err;
}

TEST_F(CliTest, TcpWithKeyAndPersistedSequences) {
  start(0, true);
  const std::string port = std::to_string(server->tcp_port());
  const std::vector<std::string> base = {"--tcp",         "127.0.0.1:" + port, "--key",
                                         config.key_path, "--state-dir",       dir.file("state")};
  auto args = base;
  args.push_back("status");
  for (int i = 0; i < 3; ++i) ASSERT_EQ(lancio(args).code, host::ExitCode::ok) << lancio(args).err;
  // The counter file holds the last sequence used; a sequence from the future (another host with a fast
  // clock) carries the counter forward instead of being replayed.
  host::SequenceSource probe(test_key(), dir.file("state"));
  const auto file = probe.state_file();
  ASSERT_FALSE(file.empty());
  const std::uint64_t stored = std::stoull(read_text(file));
  EXPECT_GT(stored, 0u);
  std::ofstream(file) << (stored + 5'000'000'000'000ull) << "\n";
  EXPECT_EQ(lancio(args).code, host::ExitCode::ok);
  EXPECT_EQ(std::stoull(read_text(file)), stored + 5'000'000'000'001ull);
  // Over TCP, a wrong key: the server refuses it, and its answer does not verify with our key either: exit 3.
  auto wrong = test_key();
  wrong[3] ^= 0x10;
  const auto wrong_key = write_file(dir.file("wrong"), wrong);
  auto bad = base;
  bad[3] = wrong_key;
  bad.push_back("status");
  const auto r = lancio(bad);
  EXPECT_EQ(r.code, host::ExitCode::cannot_connect);
  EXPECT_NE(r.err.find("wrong HMAC tag"), std::string::npos) << r.err;
}

TEST_F(CliTest, PlanImportAndInspect) {
  std::string csv = "step,c0,c1,c2,c3,c4,c5,c6,px,py,pz\n";
  for (int k = 0; k < 60; ++k) csv += std::to_string(k) + ",1,2,3,4,0.5,0.5,0.5,0.1,0.55,0.26\n";
  write_file(dir.file("in.csv"), std::span(reinterpret_cast<const std::uint8_t*>(csv.data()), csv.size()));
  const auto out = dir.file("imported.plan");
  auto r = lancio({"--json", "plan", "import", dir.file("in.csv"), "--out", out, "--modes", "v,v,v,v,t,t,t",
                   "--release-step", "55", "--lead", "0.46", "--dt", "0.01", "--target", "0.3,0.7,1.5"});
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  auto j = r.json();
  EXPECT_EQ(j["steps"], 60);
  EXPECT_EQ(j["release_step"], 55);
  EXPECT_EQ(j["modes"][6], "torque");
  EXPECT_DOUBLE_EQ(j["target"][2].get<double>(), 1.5);
  r = lancio({"inspect", out});
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  EXPECT_EQ(r.json()["kind"], "plan");
  EXPECT_EQ(r.json()["file"], out);
  // Bad CSV: exit 1 and FILE:LINE:COLUMN.
  const std::string bad = "0,1,2,3,4,5,6,7\n1,1,2,3,4,5,6\n";
  write_file(dir.file("bad.csv"), std::span(reinterpret_cast<const std::uint8_t*>(bad.data()), bad.size()));
  r = lancio({"plan", "import", dir.file("bad.csv"), "--out", dir.file("x.plan")});
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(r.err.find(dir.file("bad.csv") + ":2:1: 7 fields"), std::string::npos) << r.err;
  // Bad option value: usage.
  r = lancio({"plan", "import", dir.file("in.csv"), "--out", dir.file("x.plan"), "--modes", "v,v"});
  EXPECT_EQ(r.code, host::ExitCode::usage);
}

TEST_F(CliTest, APlanThatNamesAModelIsRefusedWithoutIt) {
  start();
  auto p = sample_plan(50);
  p->model_fingerprint = 0x0123456789abcdefull;
  const auto named = dir.file("named.plan");
  write_file(named, bytes_of(*p));
  for (const char* verb : {"upload", "run"}) {
    const auto r = lancio(with_socket({verb, named}));
    EXPECT_EQ(r.code, host::ExitCode::usage) << verb;
    EXPECT_NE(r.err.find("was made with model 0123456789abcdef (its model_fingerprint): give --model MODEL"),
              std::string::npos)
        << r.err;
    EXPECT_NE(r.err.find("--no-model"), std::string::npos) << r.err;
  }
  EXPECT_FALSE(store->has_active());  // nothing was sent
  // On purpose: accepted, and said loudly.
  const auto r = lancio(with_socket({"upload", named, "--no-model"}));
  EXPECT_EQ(r.code, host::ExitCode::ok) << r.err;
  EXPECT_NE(
      r.err.find("WARNING: --no-model: " + named + " names model 0123456789abcdef, and runs WITHOUT it"),
      std::string::npos)
      << r.err;
  EXPECT_TRUE(store->has_active());
  EXPECT_EQ(lancio(with_socket({"upload", named, "--no-model", "--model-ref", "plan"})).code,
            host::ExitCode::usage);
  // A plan with no model (model_fingerprint 0) needs none of this.
  const auto plain = lancio(with_socket({"upload", plan_path}));
  EXPECT_EQ(plain.code, host::ExitCode::ok);
  EXPECT_EQ(plain.err, "");
}

// status --wait-ready: the readiness `lancio stack` waits for (host::probe_up), for scripts that start
// lancio-rt themselves.
TEST_F(CliTest, StatusWaitReadyWaitsUntilTheControllerAnswers) {
  std::thread later([this] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    start();
  });
  const auto r = lancio(with_socket({"--json", "status", "--wait-ready", "20"}));
  later.join();
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  EXPECT_EQ(r.json()["status"]["state"], "ready");
}

TEST_F(CliTest, StatusWaitReadyGivesUpWhenNothingAnswers) {
  const auto r = lancio(with_socket({"status", "--wait-ready", "0.3"}));
  EXPECT_EQ(r.code, host::ExitCode::cannot_connect);
  EXPECT_NE(r.err.find("status: gave up waiting until lancio-rt at " + config.unix_path +
                       " is up after 0.3 s (last: cannot connect to " + config.unix_path),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.out, "");
}

TEST_F(CliTest, StatusWaitReadyReportsAFaultAndTheStatus) {
  start();
  loop->latch_fault();
  const auto r = lancio(with_socket({"--json", "status", "--wait-ready", "20"}));
  EXPECT_EQ(r.code, host::ExitCode::refused);
  EXPECT_NE(r.err.find("status: lancio-rt faulted while starting: joint_limit: joint 3 at 107.2 deg"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.json()["status"]["state"], "fault");
}

TEST_F(CliTest, StatusWaitReadyTakesARunningPlanAsUp) {
  start(1000000);
  ASSERT_EQ(lancio(with_socket({"upload", plan_path})).code, host::ExitCode::ok);
  ASSERT_EQ(lancio(with_socket({"start"})).code, host::ExitCode::ok);
  const auto r = lancio(with_socket({"--json", "status", "--wait-ready", "20"}));
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  EXPECT_EQ(r.json()["status"]["state"], "running");
}

TEST_F(CliTest, StatusWaitReadyNeedsAPositiveTime) {
  EXPECT_EQ(lancio(with_socket({"status", "--wait-ready", "0"})).code, host::ExitCode::usage);
}

TEST_F(CliTest, StatusShowsTheCounters) {
  start();
  auto r = lancio(with_socket({"--json", "status"}));
  ASSERT_EQ(r.code, host::ExitCode::ok) << r.err;
  const auto j = r.json();
  EXPECT_EQ(j["request"], "status");
  EXPECT_EQ(j["status"]["state"], "ready");
  EXPECT_EQ(j["counters"]["implausible_joint"], 11);  // FakeLoop's
  EXPECT_EQ(j["counters"]["foreign_frames"], 3);
  EXPECT_EQ(j["counters"]["clients_refused"], 0);
  r = lancio(with_socket({"status"}));
  EXPECT_NE(r.out.find("dropped readings: 11 joint, 0 palm, 0 status; foreign master frames: 3"),
            std::string::npos)
      << r.out;
}

}  // namespace
}  // namespace lancio::test
