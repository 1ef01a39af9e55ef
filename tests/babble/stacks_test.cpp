// `lancio babble --stacks` without a bus (babble_stacks.hpp): trial lists and shards, the ordered merge, the
// part-file follower, and the coordinator with stand-in stacks (tests/babble/fake_stack: no simulator) that
// finish, fail, or are interrupted: the dataset always holds its trials in trial order, nothing merged is
// lost, --resume takes the part files' trials, and the end result is byte for byte a one-stack run's.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "fake_trials.hpp"
#include "lancio/host/babble.hpp"
#include "lancio/host/babble_stacks.hpp"
#include "lancio/host/dataset.hpp"

namespace {

using namespace lancio;
namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("lancio-stacks-test-" + std::to_string(::getpid())) / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string bytes_of(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::vector<std::uint32_t> indices_of(const fs::path& p) {
  std::vector<std::uint32_t> v;
  const dataset::DatasetReader r(p);
  for (const auto& t : r.all_trials()) v.push_back(t.meta.index);
  return v;
}

std::vector<std::uint32_t> iota(std::uint32_t n) {
  std::vector<std::uint32_t> v(n);
  for (std::uint32_t i = 0; i < n; ++i) v[i] = i;
  return v;
}

TEST(TrialList, FormatsRangesAndParsesThemBack) {
  const std::vector<std::uint32_t> v{0, 1, 2, 5, 7, 8, 9, 12};
  EXPECT_EQ(babble::format_trial_list(v), "0-2,5,7-9,12");
  EXPECT_EQ(babble::parse_trial_list("0-2,5,7-9,12", 13), v);
  EXPECT_EQ(babble::parse_trial_list("4", 5), std::vector<std::uint32_t>{4});
  EXPECT_EQ(babble::format_trial_list({}), "");
}

TEST(TrialList, RefusesWhatIsNotAnAscendingListOfTrials) {
  for (const char* bad : {"", "1,,2", "a", "3-1", "2,1", "1,1", "0-20", "-1", "1-", "5 "}) {
    try {
      (void)babble::parse_trial_list(bad, 20);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("--only-trials"), std::string::npos) << e.what();
    }
  }
}

TEST(Shards, RoundRobinNoneEmpty) {
  const auto s = babble::shard_trials({0, 1, 2, 4, 6, 7, 9}, 3);
  ASSERT_EQ(s.size(), 3u);
  EXPECT_EQ(s[0], (std::vector<std::uint32_t>{0, 4, 9}));
  EXPECT_EQ(s[1], (std::vector<std::uint32_t>{1, 6}));
  EXPECT_EQ(s[2], (std::vector<std::uint32_t>{2, 7}));
  EXPECT_EQ(babble::shard_trials({3, 8}, 4).size(), 2u);
  EXPECT_TRUE(babble::shard_trials({}, 4).empty());
}

babble::GeneratorConfig session(std::uint32_t trials, const std::string& regime = "sinusoids") {
  babble::GeneratorConfig g;
  g.trials = trials;
  g.seed = 9;
  g.regime = regime;
  return g;
}

dataset::DatasetInfo info_of(const babble::GeneratorConfig& g) {
  dataset::DatasetInfo info;
  info.dt_us = g.dt_us;
  info.description = babble::describe(g);
  return info;
}

// Trials offered in any order go into the file in trial order, each once; what is not next waits.
TEST(OrderedMerge, AppendsInTrialOrderWhateverTheOrderOffered) {
  const auto dir = temp_dir("merge");
  const auto g = session(30);
  std::vector<std::uint32_t> order;
  for (std::uint32_t i = 0; i < 30; ++i)
    if (i != 4 && i != 11) order.push_back(i);  // 4 and 11 are in the file already (a resumed run)
  dataset::DatasetWriter w = dataset::DatasetWriter::create(dir / "d.lncd", info_of(g));
  babble::OrderedMerge m(w, order, "", {});
  std::vector<std::uint32_t> shuffled = order;
  std::mt19937 rng(3);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  std::vector<std::uint32_t> merged;
  for (const std::uint32_t i : shuffled) {
    ASSERT_TRUE(m.offer(test::fake_trial(g, i)));
    EXPECT_FALSE(m.offer(test::fake_trial(g, i))) << "offered twice";
    for (const auto& t : m.merge()) merged.push_back(t.meta.index);
    // The file holds exactly the prefix merged so far.
    ASSERT_EQ(indices_of(dir / "d.lncd"), merged);
    ASSERT_EQ(std::vector<std::uint32_t>(order.begin(), order.begin() + static_cast<long>(merged.size())),
              merged);
  }
  EXPECT_EQ(merged, order);
  EXPECT_FALSE(m.next());
  EXPECT_FALSE(m.offer(test::fake_trial(g, 4))) << "not one to merge";
  EXPECT_FALSE(m.offer(test::fake_trial(g, 30))) << "not one to merge";
}

// A throw that released the ball waits for its line; the line goes in right after its record.
TEST(OrderedMerge, AThrowWaitsForItsLine) {
  const auto dir = temp_dir("lines");
  const auto g = session(40, "throws");
  std::vector<std::uint32_t> with_line;
  for (std::uint32_t i = 0; i < 40; ++i)
    if (test::fake_throw_line(g, i)) with_line.push_back(i);
  ASSERT_GE(with_line.size(), 5u) << "the session's throws release the ball now and then";
  ASSERT_LT(with_line.size(), 40u);
  dataset::DatasetWriter w = dataset::DatasetWriter::create(dir / "d.lncd", info_of(g));
  const std::string lines = (dir / "d.lncd.throws.jsonl").string();
  babble::OrderedMerge m(w, iota(40), lines,
                         [&](std::uint32_t i) { return test::fake_throw_line(g, i).has_value(); });
  for (std::uint32_t i = 0; i < 40; ++i) ASSERT_TRUE(m.offer(test::fake_trial(g, i)));
  auto first = m.merge();
  EXPECT_EQ(first.size(), with_line[0]) << "up to the first throw whose line has not come";
  const std::uint32_t last = with_line.back();
  std::uint32_t no_line = 0;
  while (test::fake_throw_line(g, no_line)) ++no_line;
  EXPECT_FALSE(m.offer_line(no_line, "{}\n")) << "a line nobody waits for";
  for (const std::uint32_t i : with_line)
    if (i != last) {
      ASSERT_TRUE(m.offer_line(i, *test::fake_throw_line(g, i)));
    }
  auto second = m.merge();
  EXPECT_EQ(first.size() + second.size(), last);
  auto rest = m.merge(true);  // the last line never came: merged without it
  EXPECT_EQ(rest.size(), 40 - last);
  EXPECT_EQ(indices_of(dir / "d.lncd"), iota(40));
  std::ifstream f(lines);
  std::string expect;
  for (const std::uint32_t i : with_line)
    if (i != last) expect += *test::fake_throw_line(g, i);
  EXPECT_EQ(bytes_of(lines), expect);
}

// The follower returns each record once, only once it is whole (and nothing before the header is whole).
TEST(DatasetFollower, ReturnsRecordsAsTheyCompleteNeverAPartOne) {
  const auto dir = temp_dir("follow");
  const auto g = session(8);
  {
    dataset::DatasetWriter w = dataset::DatasetWriter::create(dir / "whole.lncd", info_of(g));
    for (std::uint32_t i = 0; i < 8; ++i) w.append(test::fake_trial(g, i));
  }
  const std::string whole = bytes_of(dir / "whole.lncd");
  const fs::path grow = dir / "grow.lncd";
  dataset::DatasetFollower f(grow);
  EXPECT_TRUE(f.poll().empty()) << "no file yet";
  std::vector<std::uint32_t> seen;
  std::size_t at = 0;
  std::mt19937 rng(5);
  while (at < whole.size()) {
    const std::size_t n = std::min<std::size_t>(whole.size() - at, 1 + rng() % 700);
    std::ofstream(grow, std::ios::binary | std::ios::app).write(whole.data() + at, static_cast<long>(n));
    at += n;
    const auto got = f.poll();
    for (const auto& t : got) {
      const auto want = test::fake_trial(g, t.meta.index).steps;
      ASSERT_EQ(t.steps.size(), want.size());
      for (std::size_t k = 0; k < want.size(); ++k) EXPECT_EQ(t.steps[k].command, want[k].command);
      seen.push_back(t.meta.index);
    }
    // Never ahead of what the file holds whole (nothing before its header is whole).
    std::size_t whole_records = 0;
    try {
      whole_records = dataset::DatasetReader(grow).report().records;
    } catch (const dataset::DatasetError&) {
      EXPECT_FALSE(f.has_header());
    }
    EXPECT_EQ(seen.size(), whole_records);
  }
  EXPECT_TRUE(f.has_header());
  EXPECT_EQ(f.info().description, babble::describe(g));
  EXPECT_EQ(seen, iota(8));
}

// ---- the coordinator with stand-in stacks ----

struct Fake {
  int die_stack = -1, die_after = -1;
  bool hang = false;
  int delay_ms = 3;
  std::atomic<int> started{0};
};

babble::StacksOptions options(const fs::path& out, const babble::GeneratorConfig& g, int stacks, Fake& fake,
                              bool resume = false) {
  babble::StacksOptions o;
  o.session.out = out.string();
  o.session.generator = g;
  o.session.resume = resume;
  o.stacks = stacks;
  o.poll_s = 0.01;
  o.command = [&fake](int k, const std::string& part, const std::string& list) {
    ++fake.started;
    babble::StackCommand c;
    c.argv = {LANCIO_FAKE_STACK,
              "--out",
              part,
              "--only-trials",
              list,
              "--delay-ms",
              std::to_string(fake.delay_ms + 2 * k)};
    if (k == fake.die_stack) {
      c.argv.insert(c.argv.end(), {"--die-after", std::to_string(fake.die_after)});
      if (fake.hang) c.argv.push_back("--hang");
    }
    c.describe = "fake stack " + std::to_string(k);
    return c;
  };
  return o;
}

// The reference: the session's trials in order, as one stack writes them.
void write_reference(const fs::path& p, const babble::GeneratorConfig& g) {
  dataset::DatasetWriter w = dataset::DatasetWriter::create(p, info_of(g));
  for (std::uint32_t i = 0; i < g.trials; ++i) w.append(test::fake_trial(g, i));
}

TEST(RunStacks, ThreeStacksWriteWhatOneStackWrites) {
  const auto dir = temp_dir("three");
  const auto g = session(25);
  write_reference(dir / "ref.lncd", g);
  Fake fake;
  const auto r = babble::run_stacks(options(dir / "d.lncd", g, 3, fake), [] { return false; });
  EXPECT_EQ(r.exit_code, host::ExitCode::ok) << r.message;
  EXPECT_EQ(r.stacks, 3);
  EXPECT_EQ(r.trials_in_file, 25u);
  EXPECT_EQ(r.kept + r.discarded, 25u);
  EXPECT_EQ(r.run_kept + r.run_discarded, 25u);
  EXPECT_DOUBLE_EQ(r.simulated_s, 5.0 * 25) << "the stacks' controller time, summed";
  EXPECT_EQ(bytes_of(dir / "d.lncd"), bytes_of(dir / "ref.lncd"));
  EXPECT_FALSE(fs::exists(babble::stacks_dir((dir / "d.lncd").string()))) << "part files cleaned up";
}

TEST(RunStacks, ThrowLinesGoInWithTheirTrialsInOrder) {
  const auto dir = temp_dir("throws");
  const auto g = session(30, "throws");
  Fake fake;
  const auto r = babble::run_stacks(options(dir / "d.lncd", g, 2, fake), [] { return false; });
  ASSERT_EQ(r.exit_code, host::ExitCode::ok) << r.message;
  EXPECT_EQ(indices_of(dir / "d.lncd"), iota(30));
  std::string expect;
  for (std::uint32_t i = 0; i < 30; ++i)
    if (const auto l = test::fake_throw_line(g, i)) expect += *l;
  EXPECT_FALSE(expect.empty());
  EXPECT_EQ(bytes_of(dir / "d.lncd.throws.jsonl"), expect);
}

// A stack that dies: the run stops (exit 1, naming the stack and its status), the dataset keeps every trial
// merged, in order; --resume with another number of stacks takes the part files' trials and ends with the
// one-stack result, nothing run twice into the file.
TEST(RunStacks, AStackThatDiesFailsTheRunAndResumeLosesNothing) {
  const auto dir = temp_dir("dies");
  const auto g = session(40);
  write_reference(dir / "ref.lncd", g);
  Fake fake;
  fake.die_stack = 1;
  fake.die_after = 4;
  const fs::path out = dir / "d.lncd";
  const auto r = babble::run_stacks(options(out, g, 3, fake), [] { return false; });
  EXPECT_EQ(r.exit_code, host::ExitCode::refused);
  EXPECT_NE(r.message.find("fake stack 1 exited with status 3"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("dying after 4 trials"), std::string::npos)
      << "its log's last lines: " << r.message;
  const auto kept = indices_of(out);
  // Stack 1 ran 1, 4, 7, 10 and died before 13: the dataset stops before 13.
  EXPECT_EQ(kept, iota(static_cast<std::uint32_t>(kept.size())));
  EXPECT_LE(kept.size(), 13u);
  EXPECT_GE(kept.size(), 1u);
  EXPECT_TRUE(fs::exists(babble::stacks_dir(out.string())));

  Fake ok;
  const auto again = babble::run_stacks(options(out, g, 2, ok, true), [] { return false; });
  ASSERT_EQ(again.exit_code, host::ExitCode::ok) << again.message;
  EXPECT_EQ(bytes_of(out), bytes_of(dir / "ref.lncd"));
  EXPECT_FALSE(fs::exists(babble::stacks_dir(out.string())));
}

// Ctrl-C: the stacks are stopped, the run exits 130 with what was merged in order; --resume completes it.
TEST(RunStacks, InterruptedThenResumed) {
  const auto dir = temp_dir("interrupt");
  const auto g = session(30);
  write_reference(dir / "ref.lncd", g);
  Fake slow;
  slow.delay_ms = 20;
  const fs::path out = dir / "d.lncd";
  int polls = 0;
  const auto r = babble::run_stacks(options(out, g, 2, slow), [&] {
    return ++polls > 1 && fs::exists(out) && dataset::DatasetReader(out).all_trials().size() >= 6;
  });
  EXPECT_EQ(r.exit_code, host::ExitCode::interrupted);
  const auto kept = indices_of(out);
  EXPECT_GE(kept.size(), 6u);
  EXPECT_LT(kept.size(), 30u);
  EXPECT_EQ(kept, iota(static_cast<std::uint32_t>(kept.size())));
  Fake ok;
  const auto again = babble::run_stacks(options(out, g, 3, ok, true), [] { return false; });
  ASSERT_EQ(again.exit_code, host::ExitCode::ok) << again.message;
  EXPECT_EQ(bytes_of(out), bytes_of(dir / "ref.lncd"));
}

// A coordinator killed mid-run (here: its run abandoned with its stacks' part files left, and the dataset's
// last record torn, as kill -9 during a write leaves it): --resume cuts the torn record, takes every trial
// the part files hold, and ends with the one-stack result.
TEST(RunStacks, ResumeAfterACrashCutsTheTornRecordAndUsesThePartFiles) {
  const auto dir = temp_dir("crash");
  const auto g = session(20);
  write_reference(dir / "ref.lncd", g);
  const fs::path out = dir / "d.lncd";
  {  // the state a kill -9 leaves: 0..5 merged, 6 half written; the stacks' part files with 6..13
    dataset::DatasetWriter w = dataset::DatasetWriter::create(out, info_of(g));
    for (std::uint32_t i = 0; i < 6; ++i) w.append(test::fake_trial(g, i));
    const fs::path sd = babble::stacks_dir(out.string());
    fs::create_directories(sd);
    for (int k = 0; k < 2; ++k) {
      dataset::DatasetWriter p =
          dataset::DatasetWriter::create(sd / ("part-1-" + std::to_string(k) + ".lncd"), info_of(g));
      for (std::uint32_t i = 6 + static_cast<std::uint32_t>(k); i < 14; i += 2)
        p.append(test::fake_trial(g, i));
    }
  }
  const std::string ref = bytes_of(dir / "ref.lncd");
  const std::string six = bytes_of(out);
  ASSERT_EQ(ref.compare(0, six.size(), six), 0);
  // The first 40 bytes of record 6, as the reference holds it.
  std::ofstream(out, std::ios::binary | std::ios::app).write(ref.data() + six.size(), 40);
  Fake fake;
  const auto r = babble::run_stacks(options(out, g, 2, fake, true), [] { return false; });
  ASSERT_EQ(r.exit_code, host::ExitCode::ok) << r.message;
  EXPECT_EQ(bytes_of(out), ref);
  EXPECT_EQ(r.run_kept + r.run_discarded, 14u);
}

}  // namespace
