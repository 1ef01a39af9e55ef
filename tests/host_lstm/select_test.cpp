// Model selection: sampling within the thesis's ranges, a sorted leaderboard, the best model saved,
// independence from --jobs.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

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
  SelectArgs a;
  auto* sub = add_select(app, a);
  app.parse("select lstm --data " + data.string() + " --trials 2 --repeat 2 --jobs 2 --seed 3 --max-epochs 2 --out " +
                best.string() + " --leaderboard " + board.string() + " --quiet",
            false);
  ASSERT_TRUE(sub->parsed());
  std::ostringstream so, se;
  ASSERT_EQ(run_select(a, false, so, se), 0) << se.str();
  EXPECT_NE(so.str().find("rank"), std::string::npos) << so.str();
  EXPECT_TRUE(std::filesystem::exists(best));
  const auto m = lstm::load_model(best);
  EXPECT_EQ(m->kind, model::Kind::lstm);
  std::ifstream f(board);
  const nlohmann::json j = nlohmann::json::parse(f);
  ASSERT_EQ(j["leaderboard"].size(), 2u);
  EXPECT_EQ(j["leaderboard"][0]["rank"], 1);
  EXPECT_LE(j["leaderboard"][0]["val_loss_mean"].get<double>(), j["leaderboard"][1]["val_loss_mean"].get<double>());
  EXPECT_EQ(j["best_fingerprint"].get<std::string>(), fmt::format("{:016x}", model::fingerprint(*m)));
  if (!narx_available()) {
    SelectArgs n = a;
    n.kind = "narx";
    EXPECT_EQ(run_select(n, false, so, se), 1);
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lancio::select
