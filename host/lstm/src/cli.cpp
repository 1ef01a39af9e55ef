// `lancio train lstm`.
#include "lancio/host/lstm_cli.hpp"

#include <fmt/format.h>
#include <fmt/ostream.h>

#include <nlohmann/json.hpp>
#include <ostream>
#include <stdexcept>

#include "lancio/host/dataset.hpp"

namespace lancio::lstm {

CLI::App* add_train_lstm(host::Commands& commands, TrainLstmArgs& a) {
  TrainOptions& o = a.options;
  CLI::App* train = commands.group(commands.root(), "train", "train a forward model from a dataset");
  auto* s = commands.add(*train, "lstm", "train an LSTM forward model (truncated BPTT, Adam, early stopping)",
                         [&a](const host::Context& c) { return run_train_lstm(a, c.json, c.out, c.err); });
  s->add_option("--data", a.data, "babbling dataset (LNCD)")->required()->check(CLI::ExistingFile);
  s->add_option("--out", a.out, "model file to write (LNCM, kind lstm)")->required();
  s->add_option("--hidden", o.hidden, "hidden units (default 41)")
      ->check(CLI::Range(1, model::kMaxLstmHidden));
  s->add_option("--lr", o.lr, "Adam learning rate (default 0.004428)")->check(CLI::PositiveNumber);
  s->add_option("--beta1", o.beta1, "Adam beta1 (default 0.8262)")->check(CLI::Range(0.0, 0.999999));
  s->add_option("--beta2", o.beta2, "Adam beta2 (default 0.9662)")->check(CLI::Range(0.0, 0.999999));
  s->add_option("--eps", o.eps, "Adam epsilon (default 1e-8)")->check(CLI::PositiveNumber);
  s->add_option("--weight-decay", o.weight_decay, "L2 weight decay, added to the gradient (default 2.746e-8)")
      ->check(CLI::NonNegativeNumber);
  s->add_option("--window", o.window, "truncated-BPTT window, steps (8, 16 or 32; default 32)")
      ->check(CLI::Range(1, 100000));
  s->add_option("--batch", o.batch, "trials per Adam step (default 1)")->check(CLI::Range(1, 1000000));
  s->add_option("--state", a.state,
                "carry: state carried across the windows of a trial (default); reset: "
                "zero state every window")
      ->check(CLI::IsMember({"carry", "reset"}));
  s->add_option("--patience", o.patience, "epochs without improvement before stopping (default 20)")
      ->check(CLI::Range(1, 1000000));
  s->add_option("--max-epochs", o.max_epochs, "at most this many epochs (default 1000)")
      ->check(CLI::Range(1, 1000000));
  s->add_option("--clip", o.clip, "gradient-norm clipping, 0 = none (default)")
      ->check(CLI::NonNegativeNumber);
  s->add_option("--seed", o.seed, "initialisation and trial-order seed (default 1)");
  s->add_option("--threads", o.threads, "worker threads (results do not depend on it; default 1)")
      ->check(CLI::Range(1, 1024));
  s->add_option("--ratio", a.ratio, "training share of the trials, by trial (default 0.7)")
      ->check(CLI::Range(0.01, 0.99));
  s->add_option("--split-seed", a.split_seed, "seed of the train/validation split (default 0)");
  s->add_flag("--command-integral", o.command_integral,
              "also feed the network the commands integrated since the trial start (the commanded joint "
              "displacement; see docs/design.md \"LSTM\")");
  s->add_flag("--quiet", a.quiet, "no per-epoch progress");
  return s;
}

host::ExitCode run_train_lstm(const TrainLstmArgs& a, bool json, std::ostream& out, std::ostream& err) {
  TrainOptions o = a.options;
  o.state = a.state == "reset" ? StateMode::reset : StateMode::carry;
  std::vector<dataset::Trial> trials;
  std::uint32_t dt_us = 10000;
  try {
    dataset::DatasetReader reader(a.data);
    err << reader.report().warning;
    trials = reader.trials();
    dt_us = reader.info().dt_us;
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return host::ExitCode::refused;
  }
  if (trials.size() < 2) {
    fmt::print(err, "lancio: {} has {} readable kept trials; training needs at least 2\n", a.data,
               trials.size());
    return host::ExitCode::refused;
  }
  o.dt_us = dt_us;
  const dataset::Split sp = dataset::split(trials, a.ratio, a.split_seed);
  const auto tr = sequences_of(sp.train), va = sequences_of(sp.test);
  fmt::print(err,
             "train lstm: {} trials ({} train, {} validation), hidden {}{}, window {}, state {}, lr {:g}, "
             "beta1 {:g}, beta2 {:g}, wd {:g}, seed {}, threads {}\n",
             trials.size(), sp.train.size(), sp.test.size(), o.hidden,
             o.command_integral ? " with the command integral" : "", o.window, a.state, o.lr, o.beta1,
             o.beta2, o.weight_decay, o.seed, o.threads);
  TrainResult r;
  try {
    r = train(tr, va, o, [&](const EpochReport& rep) {
      if (!a.quiet) fmt::print(err, "{}\n", format_progress(rep));
    });
  } catch (const std::invalid_argument& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return host::ExitCode::usage;
  }
  auto m = to_model(r.theta, r.hidden, r.norm, dt_us);
  try {
    save_model(a.out, *m);
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return host::ExitCode::refused;
  }
  const FreeRunMetrics fr = evaluate(*m, va, o.threads);
  const std::uint64_t fp = model::fingerprint(*m);
  if (json) {
    nlohmann::json j = {{"model", a.out},
                        {"fingerprint", fmt::format("{:016x}", fp)},
                        {"kind", "lstm"},
                        {"hidden", r.hidden},
                        {"command_integral", o.command_integral},
                        {"state", a.state},
                        {"window", o.window},
                        {"epochs", r.epochs},
                        {"best_epoch", r.best_epoch},
                        {"stop", r.stop_reason},
                        {"train_loss", r.train_loss_at_best},
                        {"val_loss", r.best_val_loss},
                        {"val_rmse_mm", fr.rmse_m * 1e3},
                        {"val_mean_error_mm", fr.mean_error_m * 1e3},
                        {"val_final_error_mm", fr.final_error_m * 1e3},
                        {"seconds", r.seconds},
                        {"train_trials", sp.train.size()},
                        {"val_trials", sp.test.size()}};
    out << j.dump(2) << "\n";
  } else {
    fmt::print(
        out,
        "{}: lstm hidden {}, best epoch {} of {} ({}), train loss {:.4e}, val loss {:.4e}; free run on "
        "{} validation trials: rmse {:.2f} mm, mean {:.2f} mm, final {:.2f} mm; {:.1f} s; fingerprint "
        "{:016x}\n",
        a.out, r.hidden, r.best_epoch, r.epochs, r.stop_reason, r.train_loss_at_best, r.best_val_loss,
        sp.test.size(), fr.rmse_m * 1e3, fr.mean_error_m * 1e3, fr.final_error_m * 1e3, r.seconds, fp);
  }
  return host::ExitCode::ok;
}

}  // namespace lancio::lstm
