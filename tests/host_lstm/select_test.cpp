// Model selection: sampling within the thesis's ranges, a sorted leaderboard, the best model saved,
// independence from --jobs.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "lancio/host/lstm.hpp"
#include "lancio/host/lstm_train.hpp"
#include "lancio/host/select.hpp"
#include "synthetic.hpp"

namespace lancio::select {
namespace {

TEST(Select, SamplesWithinTheThesisRanges) {
  const auto cs = sample_configs(Kind::lstm, 300, 5);
  ASSERT_EQ(cs.size(), 300u);
  int w[33] = {};
  for (const Config& c : cs) {
    EXPECT_GE(c.lr, 1e-4);
    EXPECT_LE(c.lr, 1e-2);
    EXPECT_GE(c.hidden, 30);
    EXPECT_LE(c.hidden, 90);
    EXPECT_GE(c.beta1, 0.7);
    EXPECT_LE(c.beta1, 0.999);
    EXPECT_GE(c.beta2, 0.9);
    EXPECT_LE(c.beta2, 0.98);
    EXPECT_GE(c.weight_decay, 1e-8);
    EXPECT_LE(c.weight_decay, 1e-5);
    ASSERT_TRUE(c.window == 8 || c.window == 16 || c.window == 32);
    ++w[c.window];
  }
  EXPECT_GT(w[8], 50);
  EXPECT_GT(w[16], 50);
  EXPECT_GT(w[32], 50);
  // Log-uniform: about half of the learning rates below 1e-3.
  int low = 0;
  for (const Config& c : cs) low += c.lr < 1e-3;
  EXPECT_GT(low, 100);
  EXPECT_LT(low, 200);
  const auto again = sample_configs(Kind::lstm, 300, 5);
  EXPECT_EQ(again[17].lr, cs[17].lr);
  EXPECT_EQ(again[17].hidden, cs[17].hidden);
}

Options tiny_options(int jobs) {
  Options o;
  o.kind = Kind::lstm;
  o.trials = 3;
  o.repeat = 2;
  o.jobs = jobs;
  o.seed = 4;
  o.max_epochs = 3;
  o.patience = 2;
  return o;
}

TEST(Select, TinySearchGivesASortedLeaderboardAndTheBestModel) {
  const auto trials = lstm::test::make_trials(10, 40, 6);
  const dataset::Split sp = dataset::split(trials, 0.7, 0);
  const Result r = run(sp.train, sp.test, tiny_options(2));
  ASSERT_EQ(r.leaderboard.size(), 3u);
  for (std::size_t i = 1; i < r.leaderboard.size(); ++i)
    EXPECT_LE(r.leaderboard[i - 1].mean_val, r.leaderboard[i].mean_val);
  for (const Entry& e : r.leaderboard) {
    ASSERT_EQ(e.runs.size(), 2u);
    EXPECT_NE(e.runs[0].seed, e.runs[1].seed);
    EXPECT_NEAR(e.mean_val, 0.5 * (e.runs[0].val_loss + e.runs[1].val_loss), 1e-15);
    EXPECT_GE(e.sd_val, 0.0);
  }
  ASSERT_TRUE(r.best);
  EXPECT_EQ(r.best->kind, model::Kind::lstm);
  const Entry& top = r.leaderboard.front();
  EXPECT_EQ(r.best->hidden, top.config.hidden);
  const double best_val = lstm::evaluate(*r.best, lstm::sequences_of(sp.test)).loss;
  EXPECT_NEAR(best_val, top.runs[static_cast<std::size_t>(top.best_run)].val_loss, 1e-12);
  EXPECT_LE(top.runs[static_cast<std::size_t>(top.best_run)].val_loss,
            top.runs[static_cast<std::size_t>(1 - top.best_run)].val_loss);

  // The same search with one job gives the same leaderboard.
  const Result r1 = run(sp.train, sp.test, tiny_options(1));
  ASSERT_EQ(r1.leaderboard.size(), r.leaderboard.size());
  for (std::size_t i = 0; i < r.leaderboard.size(); ++i) {
    EXPECT_EQ(r1.leaderboard[i].index, r.leaderboard[i].index);
    EXPECT_EQ(r1.leaderboard[i].mean_val, r.leaderboard[i].mean_val);
  }
  EXPECT_EQ(model::fingerprint(*r1.best), model::fingerprint(*r.best));
}

TEST(Select, CliWritesLeaderboardAndBestModel) {
  const auto dir = std::filesystem::temp_directory_path() / "lancio_select_cli_test";
  std::filesystem::create_directories(dir);
  const auto data = dir / "d.lncd", best = dir / "best.lncm", board = dir / "board.json";
  dataset::write_dataset(data, {}, lstm::test::make_trials(8, 30, 2));
  CLI::App app;
  host::Commands commands(app);
  SelectArgs a;
  auto* sub = add_select(commands, a);
  app.parse("select lstm --data " + data.string() +
                " --trials 2 --repeat 2 --jobs 2 --seed 3 --max-epochs 2 --out " + best.string() +
                " --leaderboard " + board.string() + " --quiet",
            false);
  ASSERT_TRUE(sub->parsed());
  std::ostringstream so, se;
  const host::Commands::Run* run = commands.selected();
  ASSERT_NE(run, nullptr);
  ASSERT_EQ((*run)(host::Context{false, so, se, {}}), host::ExitCode::ok) << se.str();
  EXPECT_NE(so.str().find("rank"), std::string::npos) << so.str();
  EXPECT_TRUE(std::filesystem::exists(best));
  const auto m = lstm::load_model(best);
  EXPECT_EQ(m->kind, model::Kind::lstm);
  std::ifstream f(board);
  const nlohmann::json j = nlohmann::json::parse(f);
  ASSERT_EQ(j["leaderboard"].size(), 2u);
  EXPECT_EQ(j["leaderboard"][0]["rank"], 1);
  EXPECT_LE(j["leaderboard"][0]["val_loss_mean"].get<double>(),
            j["leaderboard"][1]["val_loss_mean"].get<double>());
  EXPECT_EQ(j["best_fingerprint"].get<std::string>(), fmt::format("{:016x}", model::fingerprint(*m)));
  if (!narx_available()) {
    SelectArgs n = a;
    n.kind = "narx";
    EXPECT_EQ(run_select(n, false, so, se), host::ExitCode::refused);
  }
  std::filesystem::remove_all(dir);
}

std::vector<std::string> lines_of(const std::filesystem::path& p) {
  std::ifstream f(p);
  std::vector<std::string> out;
  for (std::string l; std::getline(f, l);) out.push_back(l);
  return out;
}

void expect_same_leaderboard(const Result& a, const Result& b) {
  ASSERT_EQ(a.leaderboard.size(), b.leaderboard.size());
  EXPECT_EQ(format_leaderboard(a), format_leaderboard(b));
  for (std::size_t i = 0; i < a.leaderboard.size(); ++i) {
    EXPECT_EQ(a.leaderboard[i].index, b.leaderboard[i].index);
    EXPECT_EQ(a.leaderboard[i].mean_val, b.leaderboard[i].mean_val);
    EXPECT_EQ(a.leaderboard[i].best_run, b.leaderboard[i].best_run);
    for (std::size_t k = 0; k < a.leaderboard[i].runs.size(); ++k) {
      EXPECT_EQ(a.leaderboard[i].runs[k].val_loss, b.leaderboard[i].runs[k].val_loss);
      EXPECT_EQ(a.leaderboard[i].runs[k].rmse_mm, b.leaderboard[i].runs[k].rmse_mm);
    }
  }
  ASSERT_TRUE(a.best && b.best);
  EXPECT_EQ(model::fingerprint(*a.best), model::fingerprint(*b.best));
}

// The journal keeps every finished run; a search stopped part-way (here: the journal cut to two runs and half
// a line, as a crash mid-write leaves it) resumes with only the missing runs and ends with the same
// leaderboard and model as the search that was not stopped.
TEST(Select, ResumeTrainsOnlyTheRunsTheJournalLacksAndGivesTheSameResult) {
  const auto dir = std::filesystem::temp_directory_path() / "lancio_select_resume_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto journal = dir / "runs.jsonl";
  const auto trials = lstm::test::make_trials(10, 40, 6);
  const dataset::Split sp = dataset::split(trials, 0.7, 0);
  Options o = tiny_options(2);
  o.journal = journal.string();
  const Result whole = run(sp.train, sp.test, o);
  EXPECT_EQ(whole.resumed, 0u);
  const auto lines = lines_of(journal);
  ASSERT_EQ(lines.size(), 1u + 6u);  // the header and the 3 x 2 runs

  // An existing journal is refused without --resume, and left as it is.
  EXPECT_THROW(run(sp.train, sp.test, o), std::runtime_error);
  EXPECT_EQ(lines_of(journal), lines);

  {
    std::ofstream f(journal, std::ios::trunc);
    f << lines[0] << "\n" << lines[1] << "\n" << lines[2] << "\n" << lines[3].substr(0, lines[3].size() / 2);
  }
  o.resume = true;
  std::ostringstream progress;
  o.progress = &progress;
  const Result resumed = run(sp.train, sp.test, o);
  EXPECT_EQ(resumed.resumed, 2u);
  EXPECT_NE(resumed.warning.find("torn last line"), std::string::npos) << resumed.warning;
  EXPECT_NE(progress.str().find("resumed 2 of 6 runs"), std::string::npos) << progress.str();
  EXPECT_NE(progress.str().find("[4/4]"), std::string::npos) << progress.str();
  EXPECT_EQ(progress.str().find("[5/"), std::string::npos) << progress.str();
  expect_same_leaderboard(whole, resumed);
  EXPECT_EQ(lines_of(journal).size(), 7u);

  // Resuming a complete journal trains nothing and still gives the result; a larger --repeat trains only the
  // new runs and gives the result of a fresh search with that --repeat.
  std::ostringstream quiet;
  o.progress = &quiet;
  const Result again = run(sp.train, sp.test, o);
  EXPECT_EQ(again.resumed, 6u);
  EXPECT_EQ(quiet.str().find("config"), std::string::npos) << quiet.str();
  expect_same_leaderboard(whole, again);
  std::ostringstream more;
  o.progress = &more;
  o.repeat = 3;
  const Result grown = run(sp.train, sp.test, o);
  EXPECT_EQ(grown.resumed, 6u);
  EXPECT_NE(more.str().find("[3/3]"), std::string::npos) << more.str();
  Options fresh = tiny_options(2);
  fresh.repeat = 3;
  expect_same_leaderboard(run(sp.train, sp.test, fresh), grown);
  std::filesystem::remove_all(dir);
}

// A journal of another search (another seed, other data, other training limits) is refused, naming what
// differs, and not changed.
TEST(Select, ResumeRefusesTheJournalOfAnotherSearch) {
  const auto dir = std::filesystem::temp_directory_path() / "lancio_select_journal_refusal_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto journal = dir / "runs.jsonl";
  const auto trials = lstm::test::make_trials(10, 40, 6);
  const dataset::Split sp = dataset::split(trials, 0.7, 0);
  Options o = tiny_options(1);
  o.trials = 1;
  o.repeat = 1;
  o.journal = journal.string();
  (void)run(sp.train, sp.test, o);
  const auto before = lines_of(journal);
  o.resume = true;
  auto refused = [&](const Options& other, const std::vector<dataset::Trial>& train,
                     const std::string& what) {
    try {
      (void)run(train, sp.test, other);
      ADD_FAILURE() << what << ": accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("another search"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
    EXPECT_EQ(lines_of(journal), before) << what;
  };
  Options seed = o;
  seed.seed = 5;
  refused(seed, sp.train, "seed");
  Options epochs = o;
  epochs.max_epochs = 4;
  refused(epochs, sp.train, "max_epochs");
  const auto other = lstm::test::make_trials(10, 40, 7);
  refused(o, dataset::split(other, 0.7, 0).train, "data_digest");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lancio::select
