// lancio::launch without a bus: child processes (/bin/sh stands in for lancio-sim and lancio-rt), finding
// programs, the two command lines, and the readiness waits.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "lancio/launch/launch.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using lancio::launch::Child;
using lancio::launch::ChildOptions;

// A fresh directory per test, removed after it.
class Launch : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "lancio-launch-test.XXXXXX").string();
    ASSERT_NE(::mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  ChildOptions sh(const std::string& name, const std::string& script) const {
    return ChildOptions{.name = name, .argv = {"/bin/sh", "-c", script}, .output_path = path(name + ".out")};
  }
  void write_file(const std::string& p, const std::string& text, fs::perms perms) const {
    std::ofstream(p) << text;
    fs::permissions(p, perms);
  }
  fs::path dir_;
};

// Waits (bounded) until the child exited; alive() reaps it.
bool ends_within(Child& c, std::chrono::milliseconds t) {
  const auto deadline = std::chrono::steady_clock::now() + t;
  while (c.alive()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

TEST_F(Launch, ChildOutputGoesToItsFileAndItsExitStatusIsKept) {
  Child c(sh("tool", "echo one; echo two >&2; exit 3"));
  EXPECT_EQ(c.command_line(), "/bin/sh -c echo one; echo two >&2; exit 3");
  ASSERT_TRUE(ends_within(c, 5s));
  EXPECT_EQ(c.exit_status(), 3);
  EXPECT_EQ(c.exit_text(), "exited with status 3");
  EXPECT_EQ(c.output(), "one\ntwo\n");
  EXPECT_EQ(c.output(4), "two\n");
  EXPECT_EQ(c.tail(1), "  two\n");
  EXPECT_EQ(c.output_size(), 8u);
  EXPECT_EQ(c.stop(), 3) << "stopping an ended child only returns its status";
}

TEST_F(Launch, TailShowsWhatALineRedrawnInPlaceShowedLast) {
  Child c(sh("bar", "printf 'start\\r\\n\\n\\r\\033[Ktrial 1\\r\\033[Ktrial 2\\nfailed\\n'"));
  ASSERT_TRUE(ends_within(c, 5s));
  EXPECT_EQ(c.tail(), "  start\n  trial 2\n  failed\n");
  EXPECT_EQ(c.tail(1), "  failed\n");
}

TEST_F(Launch, ChildAppendsToAnExistingOutputFile) {
  std::ofstream(path("tool.out")) << "=== earlier start\n";
  Child c(sh("tool", "echo again"));
  ASSERT_TRUE(ends_within(c, 5s));
  EXPECT_EQ(c.output(), "=== earlier start\nagain\n");
}

TEST_F(Launch, ChildThatCannotBeExecutedIsAnErrorNamingTheProgramAndWhy) {
  try {
    Child c(ChildOptions{.name = "lancio-rt", .argv = {path("missing")}, .output_path = path("rt.out")});
    FAIL() << "no exception";
  } catch (const lancio::launch::Error& e) {
    EXPECT_EQ(std::string(e.what()),
              "lancio-rt: cannot execute " + path("missing") + ": No such file or directory");
  }
}

TEST_F(Launch, ChildWithoutAnOutputFileIsAnError) {
  EXPECT_THROW(
      Child(ChildOptions{.name = "x", .argv = {"/bin/true"}, .output_path = path("no/such/dir/x.out")}),
      lancio::launch::Error);
}

TEST_F(Launch, StopSendsTheStopSignalAndReaps) {
  Child c(sh("sleeper", "exec sleep 30"));
  EXPECT_TRUE(c.alive());
  EXPECT_EQ(c.exit_status(), -1);
  EXPECT_EQ(c.exit_text(), "running");
  EXPECT_EQ(c.stop(), 128 + SIGTERM);
  EXPECT_FALSE(c.alive());
  EXPECT_EQ(::kill(c.pid(), 0), -1) << "reaped: the pid is gone";
}

TEST_F(Launch, StopUsesTheConfiguredSignal) {
  ChildOptions o = sh("sleeper", "exec sleep 30");
  o.stop_signal = SIGINT;
  Child c(o);
  EXPECT_EQ(c.stop(), 128 + SIGINT);
}

TEST_F(Launch, StopKillsAChildThatIgnoresTheStopSignalAfterTheGrace) {
  Child c(sh("stubborn", "trap '' TERM; echo trapped; exec sleep 30"));
  lancio::launch::wait_for_output(c, "trapped", 0, 5s);
  EXPECT_EQ(c.stop(200ms), 128 + SIGKILL);
  EXPECT_NE(c.exit_text().find("SIGKILL after it ignored the stop signal"), std::string::npos)
      << c.exit_text();
}

TEST_F(Launch, ChildRunsInItsOwnProcessGroupNicedAndWithDefaultSignals) {
  // The parent ignores SIGINT (as `lancio stack` does while CMD runs): the child must not inherit that.
  struct sigaction ignore {
  }, old{};
  ignore.sa_handler = SIG_IGN;
  ::sigaction(SIGINT, &ignore, &old);
  ChildOptions o = sh("niced", "echo $(nice); exec sleep 30");
  o.nice = 5;
  Child c(o);
  ::sigaction(SIGINT, &old, nullptr);
  lancio::launch::wait_for_output(c, "\n", 0, 5s);
  EXPECT_EQ(::getpgid(c.pid()), c.pid());
  errno = 0;
  const int mine = ::getpriority(PRIO_PROCESS, 0);
  EXPECT_EQ(std::stoi(c.output()), std::min(mine + 5, 19));
  ::kill(c.pid(), SIGINT);
  EXPECT_TRUE(ends_within(c, 5s)) << "SIGINT ignored by the child";
  EXPECT_EQ(c.exit_status(), 128 + SIGINT);
}

TEST_F(Launch, ChildStdoutCanGoToAFileOfItsOwn) {
  std::ofstream(path("summary.json")) << "an earlier run's summary\n";
  ChildOptions o = sh("tool", "echo '{}'; echo progress >&2");
  o.stdout_path = path("summary.json");
  Child c(o);
  ASSERT_TRUE(ends_within(c, 5s));
  EXPECT_EQ(c.output(), "progress\n") << "stderr alone in the output file";
  std::ifstream f(path("summary.json"));
  const std::string summary((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_EQ(summary, "{}\n") << "stdout replaces what the file held";
}

TEST_F(Launch, ChildEnvironmentIsTheParentsWithTheChangesAsked) {
  ::setenv("LANCIO_LAUNCH_TEST_KEEP", "kept", 1);
  ::setenv("LANCIO_LAUNCH_TEST_DROP", "dropped", 1);
  ::setenv("LANCIO_LAUNCH_TEST_SET", "old", 1);
  ChildOptions o = sh("env",
                      "echo \"${LANCIO_LAUNCH_TEST_KEEP}/${LANCIO_LAUNCH_TEST_DROP-unset}/"
                      "${LANCIO_LAUNCH_TEST_SET}/${LANCIO_LAUNCH_TEST_NEW}\"");
  o.set_env = {{"LANCIO_LAUNCH_TEST_SET", "new"}, {"LANCIO_LAUNCH_TEST_NEW", "added"}};
  o.unset_env = {"LANCIO_LAUNCH_TEST_DROP"};
  Child c(o);
  ASSERT_TRUE(ends_within(c, 5s));
  EXPECT_EQ(c.output(), "kept/unset/new/added\n");
  EXPECT_STREQ(std::getenv("LANCIO_LAUNCH_TEST_DROP"), "dropped") << "the parent's environment is untouched";
  for (const char* n : {"LANCIO_LAUNCH_TEST_KEEP", "LANCIO_LAUNCH_TEST_DROP", "LANCIO_LAUNCH_TEST_SET"})
    ::unsetenv(n);
}

// A wrapper (as hil/with-vcan) that started a process of its own: stopping the wrapper stops that one too.
TEST_F(Launch, AWholeGroupChildIsStoppedWithWhatItStarted) {
  ChildOptions o = sh("wrapper", "sleep 30 & echo $!; wait");
  o.whole_group = true;
  o.stop_signal = SIGINT;
  Child c(o);
  lancio::launch::wait_for_output(c, "\n", 0, 5s);
  const pid_t grandchild = std::stoi(c.output());
  EXPECT_EQ(::kill(grandchild, 0), 0) << "the wrapper's process runs";
  c.signal_stop();
  c.stop(5s);
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (::kill(grandchild, 0) == 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(10ms);
  EXPECT_NE(::kill(grandchild, 0), 0) << "the wrapper's process outlived it";
}

TEST_F(Launch, CommandPathFindsABareNameOnPathAndTakesAPathAsItIs) {
  EXPECT_EQ(lancio::launch::command_path("/bin/sh"), "/bin/sh");
  const std::string old_path = std::getenv("PATH");
  fs::create_directories(dir_ / "bin");
  write_file(path("bin/tool"), "#!/bin/sh\n", fs::perms::owner_all);
  ::setenv("PATH", (dir_ / "bin").c_str(), 1);
  const std::string found = lancio::launch::command_path("tool");
  std::string missing;
  try {
    lancio::launch::command_path("no-such-tool");
  } catch (const lancio::launch::Error& e) {
    missing = e.what();
  }
  ::setenv("PATH", old_path.c_str(), 1);
  EXPECT_EQ(found, path("bin/tool"));
  EXPECT_EQ(missing, "no-such-tool: not found on $PATH");
  EXPECT_THROW(lancio::launch::command_path(path("bin/none")), lancio::launch::Error);
}

// The parent-death signal: a process that started a child and died without stopping it (SIGKILL runs no
// destructor) takes the child with it.
TEST_F(Launch, ChildDiesWithItsParent) {
  int p[2];
  ASSERT_EQ(::pipe(p), 0);
  const pid_t parent = ::fork();
  ASSERT_GE(parent, 0);
  if (parent == 0) {
    ::close(p[0]);
    auto* c = new Child(sh("orphan", "exec sleep 30"));  // never destroyed: the parent dies first
    const pid_t pid = c->pid();
    ssize_t w = ::write(p[1], &pid, sizeof pid);
    (void)w;
    ::pause();
    ::_exit(0);
  }
  ::close(p[1]);
  pid_t child = 0;
  ASSERT_EQ(::read(p[0], &child, sizeof child), static_cast<ssize_t>(sizeof child));
  ::close(p[0]);
  ::kill(parent, SIGKILL);
  ::waitpid(parent, nullptr, 0);
  // Gone, or a zombie waiting for whoever adopted it.
  auto ended = [child] {
    std::ifstream stat("/proc/" + std::to_string(child) + "/stat");
    std::string pid, comm, state;
    if (!(stat >> pid >> comm >> state)) return true;
    return state == "Z";
  };
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (!ended() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(10ms);
  EXPECT_TRUE(ended()) << "the child of a killed parent still runs";
  ::kill(child, SIGKILL);
}

// ---- find_program ----
TEST_F(Launch, FindProgramTakesAGivenExecutableAsAnAbsolutePath) {
  write_file(path("lancio-sim"), "#!/bin/sh\n", fs::perms::owner_all);
  const fs::path cwd = fs::current_path();
  fs::current_path(dir_);
  const std::string found =
      lancio::launch::find_program({.name = "lancio-sim", .given = "./lancio-sim", .option = "--sim"});
  fs::current_path(cwd);
  EXPECT_EQ(found, (dir_ / "./lancio-sim").string());
}

TEST_F(Launch, FindProgramRefusesAGivenPathThatIsNotAnExecutableFile) {
  write_file(path("plain"), "x", fs::perms::owner_read | fs::perms::owner_write);
  for (const std::string& bad : {path("plain"), dir_.string(), path("missing")}) {
    try {
      lancio::launch::find_program({.name = "lancio-rt", .given = bad, .option = "--rt"});
      FAIL() << bad << ": no exception";
    } catch (const lancio::launch::BadProgram& e) {
      EXPECT_EQ(std::string(e.what()), "--rt " + bad + ": not an executable file");
    }
  }
}

TEST_F(Launch, FindProgramLooksBesideItselfThenOnPath) {
  const fs::path self = fs::read_symlink("/proc/self/exe");
  fs::create_directories(dir_ / "build" / "sim");
  fs::create_directories(dir_ / "bin");
  write_file(path("build/sim/lancio-sim"), "#!/bin/sh\n", fs::perms::owner_all);
  write_file(path("bin/lancio-sim"), "#!/bin/sh\n", fs::perms::owner_all);
  const std::string relative =
      fs::relative(dir_ / "build" / "sim" / "lancio-sim", self.parent_path()).string();
  const std::string old_path = std::getenv("PATH") ? std::getenv("PATH") : "";
  ::setenv("PATH", (dir_ / "bin").c_str(), 1);
  const std::string beside =
      lancio::launch::find_program({.name = "lancio-sim", .option = "--sim", .beside_self = {relative}});
  const std::string on_path = lancio::launch::find_program(
      {.name = "lancio-sim", .option = "--sim", .beside_self = {"nowhere/lancio-sim"}});
  std::string missing;
  try {
    lancio::launch::find_program({.name = "lancio-none", .option = "--none"});
  } catch (const lancio::launch::Error& e) {
    missing = e.what();
  }
  ::setenv("PATH", old_path.c_str(), 1);
  EXPECT_EQ(beside, (dir_ / "build" / "sim" / "lancio-sim").string());
  EXPECT_EQ(on_path, (dir_ / "bin" / "lancio-sim").string());
  EXPECT_EQ(missing, "cannot find lancio-none: not at " + (self.parent_path() / "lancio-none").string() +
                         ", nor on $PATH; give --none PATH");
}

// ---- the command lines ----
TEST(LaunchCommands, SimCommandLine) {
  lancio::launch::SimCommand c{.program = "/b/lancio-sim", .can = "vcan1", .profile = "icub", .seed = 7};
  EXPECT_EQ(lancio::launch::argv_of(c),
            (std::vector<std::string>{"/b/lancio-sim", "--can", "vcan1", "--mode", "lockstep", "--profile",
                                      "icub", "--seed", "7"}));
  EXPECT_EQ(lancio::launch::on_bus_line(c), "lockstep on vcan1");
  c.mode = "realtime";
  c.config = "/c/rt.toml";
  c.can_log = "/l/sim.log";
  c.quiet = true;
  c.extra = {"--drop", "0.01"};
  EXPECT_EQ(lancio::launch::argv_of(c),
            (std::vector<std::string>{"/b/lancio-sim", "--can", "vcan1", "--mode", "realtime", "--profile",
                                      "icub", "--seed", "7", "--config", "/c/rt.toml", "--log", "/l/sim.log",
                                      "--quiet", "--drop", "0.01"}));
  EXPECT_EQ(lancio::launch::on_bus_line(c), "realtime on vcan1");
}

TEST(LaunchCommands, RtCommandLine) {
  lancio::launch::RtCommand c{.program = "/b/lancio-rt"};
  EXPECT_EQ(lancio::launch::argv_of(c), (std::vector<std::string>{"/b/lancio-rt", "--can", "vcan0", "--mode",
                                                                  "lockstep", "--no-realtime"}));
  c.no_realtime = false;
  c.config = "/c/rt.toml";
  c.socket = "/s/rt.sock";
  c.can_log = "/l/rt.log";
  c.sim_reset = true;
  c.extra = {"--plan", "p.lncp"};
  EXPECT_EQ(lancio::launch::argv_of(c),
            (std::vector<std::string>{"/b/lancio-rt", "--config", "/c/rt.toml", "--can", "vcan0", "--mode",
                                      "lockstep", "--socket", "/s/rt.sock", "--log-can", "/l/rt.log",
                                      "--sim-reset", "--plan", "p.lncp"}));
}

// ---- waiting ----
TEST_F(Launch, WaitUntilReturnsOnceTheProbeSaysReady) {
  int looks = 0;
  lancio::launch::wait_until(
      "three looks", [&](std::string&) { return ++looks == 3; }, {}, 5s, 1ms);
  EXPECT_EQ(looks, 3);
}

TEST_F(Launch, WaitUntilGivesUpAfterTheTimeoutWithTheLastNote) {
  try {
    lancio::launch::wait_until(
        "it is ready",
        [](std::string& note) {
          note = "state configuring";
          return false;
        },
        {}, 200ms, 10ms);
    FAIL() << "no exception";
  } catch (const lancio::launch::Error& e) {
    EXPECT_EQ(std::string(e.what()),
              "gave up waiting until it is ready after 0.2 s (last: state configuring)");
  }
}

TEST_F(Launch, WaitUntilStopsWhenAWatchedChildDiesNamingItAndItsOutput) {
  Child sim(sh("lancio-sim", "exec sleep 30"));
  Child rt(sh("lancio-rt", "echo 'cannot open vcan0'; exit 7"));
  try {
    lancio::launch::wait_until(
        "lancio-rt is ready", [](std::string&) { return false; }, {&sim, &rt}, 30s, 5ms);
    FAIL() << "no exception";
  } catch (const lancio::launch::Error& e) {
    EXPECT_EQ(std::string(e.what()),
              "lancio-rt exited with status 7 while waiting until lancio-rt is ready; " +
                  path("lancio-rt.out") + ":\n  cannot open vcan0\n");
  }
  EXPECT_TRUE(sim.alive());
}

TEST_F(Launch, WaitUntilStopsWhenInterrupted) {
  EXPECT_THROW(lancio::launch::wait_until(
                   "never", [](std::string&) { return false; }, {}, 30s, 1ms, [] { return true; }),
               lancio::launch::Interrupted);
}

TEST_F(Launch, WaitUntilPassesOnWhatTheProbeThrows) {
  EXPECT_THROW(lancio::launch::wait_until(
                   "faulted", [](std::string&) -> bool { throw std::logic_error("fault"); }, {}, 30s),
               std::logic_error);
}

TEST_F(Launch, WaitForOutputSeesOnlyWhatCameAfterTheOffset) {
  std::ofstream(path("lancio-sim.out")) << "lockstep on vcan0 (an earlier start)\n";
  const std::size_t from = fs::file_size(path("lancio-sim.out"));
  Child late(
      sh("lancio-sim", "sleep 0.2; echo 'lancio-sim: lockstep on vcan0, profile ideal'; exec sleep 30"));
  lancio::launch::wait_for_output(late, "lockstep on vcan0", from, 10s);
  EXPECT_NE(late.output(from).find("profile ideal"), std::string::npos) << "returned before the new line";
  Child quiet(sh("quiet", "exec sleep 30"));
  EXPECT_THROW(lancio::launch::wait_for_output(quiet, "lockstep on", 0, 100ms), lancio::launch::Error);
}

}  // namespace
