// LSTM training: learns a synthetic arm, early stopping restores the best epoch, determinism, CLI.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "lancio/common/inference.hpp"
#include "lancio/host/lstm_cli.hpp"
#include "lancio/host/lstm_train.hpp"
#include "synthetic.hpp"

namespace lancio::lstm {
namespace {

struct Data {
  std::vector<Sequence> train, val;
};
Data synthetic(int ntrain, int nval, int steps, std::uint64_t seed) {
  const auto trials = test::make_trials(ntrain + nval, steps, seed);
  const dataset::Split sp = dataset::split(trials, static_cast<double>(ntrain) / (ntrain + nval), seed);
  return {sequences_of(sp.train), sequences_of(sp.test)};
}

TrainOptions small_options() {
  TrainOptions o;
  o.hidden = 16;
  o.window = 32;
  o.max_epochs = 100;
  o.patience = 20;
  o.seed = 3;
  return o;
}

TEST(LstmTrain, LearnsASyntheticArmFromZeroState) {
  const Data d = synthetic(100, 40, 120, 21);
  const TrainOptions o = small_options();
  const TrainResult r = train(d.train, d.val, o);
  ASSERT_FALSE(r.history.empty());
  const Vector theta0 = init_parameters(o.hidden, o.seed);
  const double before = evaluate(theta0, o.hidden, r.norm, d.val).loss;
  const FreeRunMetrics after = evaluate(*r.model(), d.val);
  EXPECT_NEAR(after.loss, r.best_val_loss, 1e-12 * std::max(1.0, r.best_val_loss));
  EXPECT_LT(after.loss, before / 10.0) << "before " << before << " after " << after.loss;
  EXPECT_GT(r.best_epoch, 0);
  std::printf("synthetic arm: val loss %.4g -> %.4g (x%.0f), free-run rmse %.2f mm, best epoch %d of %d\n",
              before, after.loss, before / after.loss, after.rmse_m * 1e3, r.best_epoch, r.epochs);
  // The palm moves by a few cm in these trials; the free run should be within a few mm.
  EXPECT_LT(after.rmse_m, 0.005) << after.rmse_m;
  // The model passes the format's checks.
  model::ModelError e;
  EXPECT_TRUE(model::check(*r.model(), e)) << e.field << " " << e.reason;
}

TEST(LstmTrain, TheCommandIntegralTellsASmallNetworkWhereTheArmIs) {
  // The synthetic palm is a function of the joints, which integrate the (lagged) commands: with the integral
  // as an input the same small network, trained the same way, runs freely with a smaller error, and its
  // model file carries the flag and runs in the firmware kernel as trained.
  const Data d = synthetic(60, 20, 150, 31);
  TrainOptions o = small_options();
  o.hidden = 8;
  o.max_epochs = 40;
  const TrainResult plain = train(d.train, d.val, o);
  o.command_integral = true;
  const TrainResult integral = train(d.train, d.val, o);
  const FreeRunMetrics a = evaluate(*plain.model(), d.val), b = evaluate(*integral.model(), d.val);
  std::printf("synthetic arm, LSTM-8, 40 epochs: free-run rmse %.2f mm, with the command integral %.2f mm\n",
              a.rmse_m * 1e3, b.rmse_m * 1e3);
  EXPECT_LT(b.rmse_m, 0.5 * a.rmse_m);
  const auto m = integral.model();
  EXPECT_TRUE(m->command_integral);
  EXPECT_NEAR(b.loss, integral.best_val_loss, 1e-12 * std::max(1.0, integral.best_val_loss));
  static model::LstmKernel<> kernel;
  ASSERT_TRUE(static_cast<bool>(kernel.configure(*m)));
  kernel.reset();
  const Sequence& s = d.val.front();
  double worst = 0;
  Rollout ro(*m);
  const RowMatrix Y = ro.forward(s.u.transpose());
  for (Eigen::Index k = 0; k < s.u.cols(); ++k) {
    model::Command u;
    for (int j = 0; j < kInputs; ++j) u[static_cast<std::size_t>(j)] = s.u(j, k);
    const model::Palm p = kernel.step(u);
    for (int c = 0; c < kOutputs; ++c)
      worst = std::max(worst, std::abs(p[static_cast<std::size_t>(c)] - Y(k, c)));
  }
  EXPECT_LT(worst, 1e-12);
}

TEST(LstmTrain, EarlyStoppingRestoresTheBestEpoch) {
  // Few trials with noisy targets and a big network: it overfits, the validation loss turns up, patience
  // stops the run, and the returned weights are the best epoch's, not the last.
  const auto trials_tr = test::make_trials(3, 60, 5, 0.02);
  const auto trials_va = test::make_trials(8, 60, 99, 0.02);
  TrainOptions o;
  o.hidden = 48;
  o.lr = 0.02;
  o.window = 8;
  o.patience = 4;
  o.max_epochs = 400;
  o.seed = 2;
  const TrainResult r = train(sequences_of(trials_tr), sequences_of(trials_va), o);
  ASSERT_EQ(r.stop_reason, "patience");
  EXPECT_EQ(r.epochs, r.best_epoch + o.patience);
  ASSERT_GE(r.best_epoch, 1);
  double best = r.history.front().val_loss;
  int arg = 1;
  for (const EpochReport& e : r.history)
    if (e.val_loss < best) {
      best = e.val_loss;
      arg = e.epoch;
    }
  EXPECT_EQ(arg, r.best_epoch);
  EXPECT_EQ(r.history[static_cast<std::size_t>(r.best_epoch - 1)].val_loss, r.best_val_loss);
  const double restored = evaluate(r.theta, r.hidden, r.norm, sequences_of(trials_va)).loss;
  EXPECT_NEAR(restored, r.best_val_loss, 1e-12 * r.best_val_loss);
  EXPECT_GT(r.history.back().val_loss, r.best_val_loss);  // the last epoch was worse
}

TEST(LstmTrain, DeterministicForASeedAndIndependentOfThreads) {
  const Data d = synthetic(12, 4, 50, 8);
  TrainOptions o = small_options();
  o.max_epochs = 5;
  o.batch = 4;
  const TrainResult a = train(d.train, d.val, o);
  const TrainResult b = train(d.train, d.val, o);
  EXPECT_TRUE(a.theta == b.theta);  // bitwise
  EXPECT_EQ(a.best_val_loss, b.best_val_loss);
  o.threads = 3;
  const TrainResult c = train(d.train, d.val, o);
  EXPECT_TRUE(a.theta == c.theta);
  o.threads = 1;
  o.seed = 4;
  const TrainResult e = train(d.train, d.val, o);
  EXPECT_FALSE(a.theta == e.theta);
}

TEST(LstmTrain, ResetModeAndBadOptions) {
  const Data d = synthetic(8, 3, 40, 2);
  TrainOptions o = small_options();
  o.max_epochs = 3;
  o.state = StateMode::reset;
  const TrainResult r = train(d.train, d.val, o);
  EXPECT_EQ(r.epochs, 3);
  EXPECT_TRUE(std::isfinite(r.best_val_loss));
  o.beta1 = 1.0;
  EXPECT_THROW(train(d.train, d.val, o), std::invalid_argument);
  o = small_options();
  EXPECT_THROW(train({}, d.val, o), std::invalid_argument);
  o.hidden = 200;
  EXPECT_THROW(train(d.train, d.val, o), std::invalid_argument);
}

TEST(LstmTrain, CliTrainsAndWritesAModel) {
  const auto dir = std::filesystem::temp_directory_path() / "lancio_lstm_cli_test";
  std::filesystem::create_directories(dir);
  const auto data = dir / "d.lncd", out = dir / "m.lncm";
  dataset::write_dataset(data, {}, test::make_trials(10, 40, 3));
  TrainLstmArgs a;
  a.data = data.string();
  a.out = out.string();
  a.options.hidden = 8;
  a.options.max_epochs = 3;
  a.quiet = true;
  std::ostringstream so, se;
  ASSERT_EQ(run_train_lstm(a, true, so, se), host::ExitCode::ok) << se.str();
  EXPECT_NE(so.str().find("\"val_rmse_mm\""), std::string::npos) << so.str();
  const auto m = load_model(out);
  EXPECT_EQ(m->kind, model::Kind::lstm);
  EXPECT_EQ(m->hidden, 8);
  // Through CLI11 as `lancio train lstm` would parse it.
  CLI::App app;
  host::Commands commands(app);
  TrainLstmArgs b;
  auto* sub = add_train_lstm(commands, b);
  const std::string cmd = "train lstm --data " + data.string() + " --out " + out.string() +
                          " --hidden 5 --window 8 --max-epochs 2 --state reset --seed 9 --quiet";
  app.parse(cmd, false);
  ASSERT_TRUE(sub->parsed());
  EXPECT_EQ(b.options.hidden, 5);
  EXPECT_EQ(b.options.window, 8);
  EXPECT_EQ(b.state, "reset");
  // The verb runs run_train_lstm(b) when it is the one given.
  const host::Commands::Run* run = commands.selected();
  ASSERT_NE(run, nullptr);
  EXPECT_EQ((*run)(host::Context{false, so, se, {}}), host::ExitCode::ok) << se.str();
  b.data = (dir / "missing.lncd").string();
  EXPECT_EQ(run_train_lstm(b, false, so, se), host::ExitCode::refused);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lancio::lstm
