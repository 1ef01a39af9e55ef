// Random-search model selection (LSTM; NARX through host/narx when it is linked in).
#include "lancio/host/select.hpp"

#include <fmt/format.h>
#include <fmt/ostream.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <limits>
#include <optional>
#include <ostream>
#include <random>
#include <stdexcept>

#include "journal.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/host/lstm.hpp"
#include "lancio/host/lstm_train.hpp"
#if LANCIO_SELECT_HAVE_NARX
#include "lancio/host/narx.hpp"
#include "lancio/host/narx_train.hpp"
#endif
#include "workers.hpp"

namespace lancio::select {
namespace {

using Clock = std::chrono::steady_clock;

// Runs in the journal, for the message of a signal that stops the search (mpirun ends every rank with SIGTERM
// when one of them dies).
std::atomic<std::size_t> runs_kept{0};
char stop_message_tail[512];
void stopped_by_signal(int sig) {
  static const char head[] =
      "\nlancio: select stopped by a signal (under mpirun: a rank died, or the job was cancelled); ";
  (void)!::write(2, head, sizeof head - 1);
  char digits[24];
  std::size_t n = runs_kept.load(), len = 0;
  do {
    digits[sizeof digits - 1 - len++] = static_cast<char>('0' + n % 10);
    n /= 10;
  } while (n > 0 && len < sizeof digits);
  (void)!::write(2, digits + sizeof digits - len, len);
  (void)!::write(2, stop_message_tail, std::strlen(stop_message_tail));
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}
void keep_journal_on_signals(const std::string& journal) {
  std::snprintf(
      stop_message_tail, sizeof stop_message_tail,
      " finished runs are kept in %.400s: run the same command with --resume to train only the rest\n",
      journal.c_str());
  std::signal(SIGTERM, stopped_by_signal);
  std::signal(SIGINT, stopped_by_signal);
}

double uniform01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}
double uniform(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * uniform01(rng);
}
double log_uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::exp(uniform(rng, std::log(lo), std::log(hi)));
}
int uniform_int(std::mt19937_64& rng, int lo, int hi) {  // inclusive
  return lo + static_cast<int>(rng() % static_cast<std::uint64_t>(hi - lo + 1));
}
std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}
std::uint64_t run_seed(std::uint64_t seed, int config, int repeat) {
  return splitmix(splitmix(splitmix(seed) ^ static_cast<std::uint64_t>(config)) ^
                  static_cast<std::uint64_t>(repeat));
}

const char* kind_name(Kind k) {
  return k == Kind::lstm ? "lstm" : "narx";
}

struct RunOutput {
  Run run;
  std::unique_ptr<model::Model> model;
};

RunOutput run_lstm(const Config& c, std::uint64_t seed, const std::vector<lstm::Sequence>& tr,
                   const std::vector<lstm::Sequence>& va, const Options& o) {
  lstm::TrainOptions t;
  t.hidden = c.hidden;
  t.lr = c.lr;
  t.beta1 = c.beta1;
  t.beta2 = c.beta2;
  t.weight_decay = c.weight_decay;
  t.window = c.window;
  t.patience = o.patience;
  t.max_epochs = o.max_epochs;
  t.command_integral = o.command_integral;
  t.seed = seed;
  t.threads = 1;
  const lstm::TrainResult r = lstm::train(tr, va, t);
  RunOutput out;
  out.model = r.model();
  const lstm::FreeRunMetrics m = lstm::evaluate(*out.model, va, 1);
  out.run.seed = seed;
  out.run.val_loss = m.loss;
  out.run.train_loss = r.train_loss_at_best;
  out.run.rmse_mm = m.rmse_m * 1e3;
  out.run.mean_error_mm = m.mean_error_m * 1e3;
  out.run.final_error_mm = m.final_error_m * 1e3;
  out.run.epochs = r.epochs;
  out.run.best_epoch = r.best_epoch;
  out.run.seconds = r.seconds;
  out.run.stop = r.stop_reason;
  return out;
}

#if LANCIO_SELECT_HAVE_NARX
RunOutput run_narx(const Config& c, std::uint64_t seed, const std::vector<dataset::Trial>& tr,
                   const std::vector<dataset::Trial>& va, const Options& o) {
  const auto t0 = Clock::now();
  narx::TrainOptions t;
  t.hidden = c.hidden;
  t.ny = c.ny;
  t.nu = c.nu;
  t.seed = seed;
  t.threads = 1;
  if (o.narx_epochs > 0) t.epochs = o.narx_epochs;
  narx::TrainReport rep;
  const narx::NarxNet net = narx::train_narx(tr, t, &rep);
  RunOutput out;
  out.model = net.to_model_ptr();
  // Free run of every held-out trial from its start (rest state at the measured setup palm).
  double sse_n = 0, sse = 0, dist = 0, final_dist = 0, steps = 0, used = 0;
  for (const dataset::Trial& trial : va) {
    if (trial.steps.size() < 2) continue;
    std::vector<narx::Vec7> u(trial.steps.size() - 1);
    for (std::size_t k = 0; k + 1 < trial.steps.size(); ++k) u[k] = trial.steps[k].command;
    const narx::Rollout ro = narx::rollout(net, narx::rest_state(net, trial.steps[0].palm), u);
    for (std::size_t k = 0; k < ro.palm.size(); ++k) {
      double d2 = 0;
      for (int a = 0; a < 3; ++a) {
        const auto ua = static_cast<std::size_t>(a);
        const double e = ro.palm[k][ua] - trial.steps[k + 1].palm[ua];
        d2 += e * e;
        const double en = e / net.output_norm.scale[ua];
        sse_n += std::isfinite(en) ? en * en : std::numeric_limits<double>::infinity();
      }
      sse += d2;
      dist += std::sqrt(d2);
      if (k + 1 == ro.palm.size()) final_dist += std::sqrt(d2);
      steps += 1;
    }
    used += 1;
  }
  out.run.seed = seed;
  out.run.val_loss = steps > 0 ? sse_n / (3 * steps) : std::numeric_limits<double>::quiet_NaN();
  out.run.train_loss = rep.closed_epochs > 0 ? rep.closed_train_mse : rep.open_train_mse;
  out.run.rmse_mm = steps > 0 ? std::sqrt(sse / steps) * 1e3 : 0;
  out.run.mean_error_mm = steps > 0 ? dist / steps * 1e3 : 0;
  out.run.final_error_mm = used > 0 ? final_dist / used * 1e3 : 0;
  out.run.epochs = rep.open_epochs + rep.closed_epochs;
  out.run.best_epoch = out.run.epochs;
  out.run.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  out.run.stop = rep.stop_reason_open + (rep.stop_reason_closed.empty() ? "" : "/" + rep.stop_reason_closed);
  return out;
}
#endif

void stats(const std::vector<double>& v, double& mean, double& sd) {
  mean = 0;
  sd = 0;
  if (v.empty()) return;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  if (v.size() < 2) return;
  for (double x : v) sd += (x - mean) * (x - mean);
  sd = std::sqrt(sd / static_cast<double>(v.size() - 1));  // sample standard deviation
}

std::string duration_text(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  if (s < 60) return fmt::format("{:.0f}s", s);
  if (s < 3600) return fmt::format("{}m{:02}s", static_cast<int>(s / 60), static_cast<int>(s) % 60);
  return fmt::format("{}h{:02}m", static_cast<int>(s / 3600), (static_cast<int>(s) / 60) % 60);
}

}  // namespace

bool narx_available() {
  return LANCIO_SELECT_HAVE_NARX != 0;
}

std::vector<Config> sample_configs(Kind kind, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<Config> out;
  for (int i = 0; i < n; ++i) {
    Config c;
    c.kind = kind;
    if (kind == Kind::lstm) {
      c.lr = log_uniform(rng, 1e-4, 1e-2);
      c.hidden = uniform_int(rng, 30, 90);
      c.beta1 = std::min(uniform(rng, 0.7, 1.0), 0.999);
      c.beta2 = uniform(rng, 0.9, 0.98);
      c.weight_decay = log_uniform(rng, 1e-8, 1e-5);
      static constexpr int kWindows[] = {8, 16, 32};
      c.window = kWindows[rng() % 3];
    } else {
      c.hidden = uniform_int(rng, 5, 40);
      c.ny = uniform_int(rng, 1, 4);
      c.nu = uniform_int(rng, 1, 4);
    }
    out.push_back(c);
  }
  return out;
}

std::string describe(const Config& c) {
  if (c.kind == Kind::lstm)
    return fmt::format("hidden {:>2} lr {:.3e} beta1 {:.4f} beta2 {:.4f} wd {:.3e} window {:>2}", c.hidden,
                       c.lr, c.beta1, c.beta2, c.weight_decay, c.window);
  return fmt::format("hidden {:>2} ny {} nu {}", c.hidden, c.ny, c.nu);
}

nlohmann::json to_json(const Config& c) {
  if (c.kind == Kind::lstm)
    return {{"kind", "lstm"},    {"hidden", c.hidden}, {"lr", c.lr},
            {"beta1", c.beta1},  {"beta2", c.beta2},   {"weight_decay", c.weight_decay},
            {"window", c.window}};
  return {{"kind", "narx"}, {"hidden", c.hidden}, {"ny", c.ny}, {"nu", c.nu}};
}

Result run(const std::vector<dataset::Trial>& train_trials, const std::vector<dataset::Trial>& val_trials,
           const Options& o) {
  if (o.trials < 1 || o.repeat < 1 || o.jobs < 1)
    throw std::invalid_argument("select: --trials, --repeat and --jobs must be >= 1");
  if (train_trials.empty() || val_trials.empty())
    throw std::invalid_argument("select: empty training or held-out set");
  if (o.kind == Kind::narx && !narx_available())
    throw std::runtime_error("select: this build has no NARX trainer (host/narx is not linked in)");
  const auto t0 = Clock::now();
  const std::vector<Config> configs = sample_configs(o.kind, o.trials, o.seed);
  const std::vector<lstm::Sequence> tr = lstm::sequences_of(train_trials),
                                    va = lstm::sequences_of(val_trials);
  const bool gathering = !o.ranks || o.ranks->rank() == 0;

  const int tasks = o.trials * o.repeat;
  std::vector<detail::RunRecord> outputs(static_cast<std::size_t>(tasks));
  std::vector<bool> have(static_cast<std::size_t>(tasks), false);
  Result r;
  std::optional<detail::Journal> journal;
  std::exception_ptr journal_failed;
  if (gathering && !o.journal.empty()) {
    try {
      journal.emplace(o.journal, detail::search_identity(o, detail::data_digest(train_trials, val_trials)),
                      o.resume);
      r.warning = journal->warning();
      for (const std::string& line : journal->take_records()) {
        detail::RunRecord rec = detail::decode_record(line);
        // Runs beyond this search's --trials / --repeat stay in the journal for a larger search.
        if (rec.config < 0 || rec.config >= o.trials || rec.repeat < 0 || rec.repeat >= o.repeat) continue;
        const auto t = static_cast<std::size_t>(rec.config * o.repeat + rec.repeat);
        if (have[t]) continue;
        if (rec.run.seed != run_seed(o.seed, rec.config, rec.repeat))
          throw std::runtime_error(fmt::format("{}: config {} run {} has seed {}, this search gives it {}",
                                               o.journal, rec.config, rec.repeat, rec.run.seed,
                                               run_seed(o.seed, rec.config, rec.repeat)));
        outputs[t] = std::move(rec);
        have[t] = true;
        ++r.resumed;
      }
    } catch (...) {
      journal_failed = std::current_exception();
    }
  }
  // Under MPI every rank learns whether rank 0 could open and read the journal (else the others would wait
  // for ever).
  if (o.ranks && !o.ranks->all(!journal_failed) && !journal_failed) throw detail::StoppedByRank0();
  if (journal_failed) std::rethrow_exception(journal_failed);
  if (o.progress && r.resumed > 0)
    fmt::print(*o.progress, "resumed {} of {} runs from {}\n", r.resumed, tasks, o.journal);

  detail::Work work;
  for (int t = 0; t < tasks; ++t)
    if (!have[static_cast<std::size_t>(t)]) work.tasks.push_back(t);
  work.compute = [&](int t) {
    const int ci = t / o.repeat, ri = t % o.repeat;
    const Config& c = configs[static_cast<std::size_t>(ci)];
    const std::uint64_t seed = run_seed(o.seed, ci, ri);
    detail::RunRecord rec;
    rec.config = ci;
    rec.repeat = ri;
    try {
#if LANCIO_SELECT_HAVE_NARX
      RunOutput ro = c.kind == Kind::lstm ? run_lstm(c, seed, tr, va, o)
                                          : run_narx(c, seed, train_trials, val_trials, o);
#else
      RunOutput ro = run_lstm(c, seed, tr, va, o);
#endif
      rec.run = std::move(ro.run);
      rec.model = std::move(ro.model);
    } catch (const std::exception& e) {
      rec.error = e.what();
      rec.run = Run{};
      rec.run.seed = seed;
      rec.run.val_loss = std::numeric_limits<double>::quiet_NaN();
      rec.run.stop = "error";
    }
    return detail::encode_record(rec, c);
  };
  const std::size_t to_train = work.tasks.size();
  std::size_t done = 0;
  work.collect = [&](int t, std::string&& line, int rank) {
    if (journal) {
      journal->append(line);
      runs_kept.store(journal->runs());
    }
    detail::RunRecord rec = detail::decode_record(line);
    const std::size_t ut = static_cast<std::size_t>(t);
    ++done;
    if (o.progress) {
      const double el = std::chrono::duration<double>(Clock::now() - t0).count();
      const std::string where =
          o.ranks && o.ranks->size() > 1 ? fmt::format(" (rank {})", rank) : std::string();
      fmt::print(*o.progress,
                 "[{}/{}] config {} run {}{}: val {:.4e}, rmse {:.2f} mm, {} epochs ({}), {:.1f} s; elapsed "
                 "{}, eta {}\n",
                 done, to_train, rec.config, rec.repeat, where, rec.run.val_loss, rec.run.rmse_mm,
                 rec.run.epochs, rec.run.stop, rec.run.seconds, duration_text(el),
                 duration_text(el / static_cast<double>(done) * static_cast<double>(to_train - done)));
      if (!rec.error.empty()) fmt::print(*o.progress, "  error: {}\n", rec.error);
      o.progress->flush();
    }
    outputs[ut] = std::move(rec);
    have[ut] = true;
  };
  if (journal) runs_kept.store(journal->runs());
  detail::run_tasks(work, o.jobs, o.ranks);
  if (!gathering) {
    r.gathered = false;
    return r;
  }

  r.train_trials = train_trials.size();
  r.val_trials = val_trials.size();
  for (int ci = 0; ci < o.trials; ++ci) {
    Entry e;
    e.index = ci;
    e.config = configs[static_cast<std::size_t>(ci)];
    std::vector<double> vals, rmses, trains, epochs;
    double best = std::numeric_limits<double>::infinity();
    for (int ri = 0; ri < o.repeat; ++ri) {
      const Run& run = outputs[static_cast<std::size_t>(ci * o.repeat + ri)].run;
      e.runs.push_back(run);
      vals.push_back(std::isfinite(run.val_loss) ? run.val_loss : std::numeric_limits<double>::infinity());
      rmses.push_back(run.rmse_mm);
      trains.push_back(run.train_loss);
      epochs.push_back(run.epochs);
      if (vals.back() < best) {
        best = vals.back();
        e.best_run = ri;
      }
    }
    stats(vals, e.mean_val, e.sd_val);
    stats(rmses, e.mean_rmse_mm, e.sd_rmse_mm);
    double sd = 0;
    stats(trains, e.mean_train, sd);
    stats(epochs, e.mean_epochs, sd);
    if (!std::isfinite(e.mean_val)) e.mean_val = std::numeric_limits<double>::infinity();
    r.leaderboard.push_back(std::move(e));
  }
  std::stable_sort(r.leaderboard.begin(), r.leaderboard.end(),
                   [](const Entry& a, const Entry& b) { return a.mean_val < b.mean_val; });
  const Entry& top = r.leaderboard.front();
  r.best = std::move(outputs[static_cast<std::size_t>(top.index * o.repeat + top.best_run)].model);
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return r;
}

nlohmann::json to_json(const Result& r, const Options& o) {
  auto num = [](double x) -> nlohmann::json {
    return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr);
  };
  nlohmann::json board = nlohmann::json::array();
  for (std::size_t rank = 0; rank < r.leaderboard.size(); ++rank) {
    const Entry& e = r.leaderboard[rank];
    nlohmann::json runs = nlohmann::json::array();
    for (const Run& run : e.runs)
      runs.push_back({{"seed", run.seed},
                      {"val_loss", num(run.val_loss)},
                      {"train_loss", num(run.train_loss)},
                      {"rmse_mm", num(run.rmse_mm)},
                      {"mean_error_mm", num(run.mean_error_mm)},
                      {"final_error_mm", num(run.final_error_mm)},
                      {"epochs", run.epochs},
                      {"best_epoch", run.best_epoch},
                      {"seconds", run.seconds},
                      {"stop", run.stop}});
    board.push_back({{"rank", rank + 1},
                     {"config_index", e.index},
                     {"config", to_json(e.config)},
                     {"val_loss_mean", num(e.mean_val)},
                     {"val_loss_sd", num(e.sd_val)},
                     {"rmse_mm_mean", num(e.mean_rmse_mm)},
                     {"rmse_mm_sd", num(e.sd_rmse_mm)},
                     {"train_loss_mean", num(e.mean_train)},
                     {"epochs_mean", e.mean_epochs},
                     {"best_run", e.best_run},
                     {"runs", runs}});
  }
  nlohmann::json j = {{"kind", kind_name(o.kind)},
                      {"command_integral", o.kind == Kind::lstm && o.command_integral},
                      {"trials", o.trials},
                      {"repeat", o.repeat},
                      {"seed", o.seed},
                      {"ratio", o.ratio},
                      {"split_seed", o.split_seed},
                      {"train_trials", r.train_trials},
                      {"val_trials", r.val_trials},
                      {"seconds", r.seconds},
                      {"leaderboard", board}};
  if (r.best) j["best_fingerprint"] = fmt::format("{:016x}", model::fingerprint(*r.best));
  return j;
}

std::string format_leaderboard(const Result& r) {
  std::string s = fmt::format("{:>4} {:>6}  {:<24} {:<24} {:>6}  config\n", "rank", "cfg",
                              "val loss (mean ± sd)", "free-run rmse mm", "epochs");
  for (std::size_t rank = 0; rank < r.leaderboard.size(); ++rank) {
    const Entry& e = r.leaderboard[rank];
    s += fmt::format("{:>4} {:>6}  {:<24} {:<24} {:>6.1f}  {}\n", rank + 1, e.index,
                     fmt::format("{:.4e} ± {:.2e}", e.mean_val, e.sd_val),
                     fmt::format("{:.2f} ± {:.2f}", e.mean_rmse_mm, e.sd_rmse_mm), e.mean_epochs,
                     describe(e.config));
  }
  return s;
}

CLI::App* add_select(host::Commands& commands, SelectArgs& a) {
  Options& o = a.options;
  auto* s =
      commands.add(commands.root(), "select", "model selection by random search over the thesis's ranges",
                   [&a](const host::Context& c) { return run_select(a, c.json, c.out, c.err); });
  s->add_option("KIND", a.kind, "narx or lstm")->required()->check(CLI::IsMember({"narx", "lstm"}));
  s->add_option("--data", a.data, "babbling dataset (LNCD)")->required()->check(CLI::ExistingFile);
  s->add_option("--trials", o.trials, "configurations to try (default 20)")->check(CLI::Range(1, 100000));
  s->add_option("--repeat", o.repeat, "trainings per configuration (default 3)")->check(CLI::Range(1, 1000));
  s->add_option("--jobs", o.jobs,
                "runs trained in parallel (per MPI rank; default 1; results do not depend on it)")
      ->check(CLI::Range(1, 1024));
  s->add_option("--seed", o.seed, "search seed: configurations and run seeds (default 1)");
  s->add_option("--out", a.out, "write the best model here (LNCM)");
  s->add_option("--leaderboard", a.leaderboard, "write the leaderboard as JSON here");
  s->add_option("--max-epochs", o.max_epochs, "LSTM: at most this many epochs per run (default 1000)")
      ->check(CLI::Range(1, 1000000));
  s->add_option("--patience", o.patience, "LSTM: early-stopping patience (default 20)")
      ->check(CLI::Range(1, 1000000));
  s->add_flag("--command-integral", o.command_integral,
              "LSTM: every candidate also takes the commands integrated since the trial start as input (as "
              "`lancio train lstm --command-integral`)");
  s->add_option("--narx-epochs", o.narx_epochs, "NARX: open-loop LM epochs (default: the trainer's)")
      ->check(CLI::Range(1, 1000000));
  s->add_option("--ratio", o.ratio, "training share of the trials, by trial (default 0.7)")
      ->check(CLI::Range(0.01, 0.99));
  s->add_option("--split-seed", o.split_seed, "seed of the train/held-out split (default 0)");
  s->add_option("--journal", o.journal,
                "append every finished run (with its model) to this file as it ends; required under mpirun");
  s->add_flag("--resume", o.resume, "continue the search of --journal: train only the runs it does not hold");
  s->add_flag("--quiet", a.quiet, "no per-run progress");
  return s;
}

host::ExitCode run_select(const SelectArgs& a, bool json, std::ostream& out, std::ostream& err) {
  Options o = a.options;
  o.kind = a.kind == "narx" ? Kind::narx : Kind::lstm;
  if (o.resume && o.journal.empty()) {
    fmt::print(err,
               "lancio: select: --resume needs --journal FILE (the journal of the search to continue)\n");
    return host::ExitCode::usage;
  }
  // Under an MPI launcher: join the ranks. Every rank parses the same arguments, so every check before the
  // first collective gives the same answer everywhere.
  std::unique_ptr<detail::Ranks> ranks;
  if (detail::Ranks::launched()) {
    if (!detail::Ranks::available()) {
      const char* n = std::getenv("OMPI_COMM_WORLD_SIZE");
      if (!n) n = std::getenv("PMI_SIZE");
      if (!n || std::atoi(n) > 1) {
        fmt::print(err,
                   "lancio: select: started by an MPI launcher, but this lancio was built without MPI: every "
                   "process would run the whole search and write the same files (install libopenmpi-dev and "
                   "rebuild, or run one process)\n");
        return host::ExitCode::refused;
      }
    } else {
      try {
        ranks = std::make_unique<detail::Ranks>();
      } catch (const std::exception& e) {
        fmt::print(err, "lancio: select: {}\n", e.what());
        return host::ExitCode::refused;
      }
      if (ranks->size() == 1) ranks.reset();  // one rank: this process alone
    }
  }
  const bool rank0 = !ranks || ranks->rank() == 0;
  const std::string who = ranks && !rank0 ? fmt::format("lancio: rank {}: ", ranks->rank()) : "lancio: ";
  if (ranks && o.journal.empty()) {
    if (rank0)
      fmt::print(
          err,
          "lancio: select: under mpirun give --journal FILE, so that a rank that dies does not lose the "
          "finished runs\n");
    return host::ExitCode::usage;
  }
  o.ranks = ranks.get();
  o.progress = a.quiet || !rank0 ? nullptr : &err;
  if (o.kind == Kind::narx && o.command_integral) {
    if (rank0)
      fmt::print(err,
                 "lancio: select narx: --command-integral is an LSTM option (the NARX search keeps the "
                 "thesis's regressors)\n");
    return host::ExitCode::usage;
  }
  if (o.kind == Kind::narx && !narx_available()) {
    if (rank0) fmt::print(err, "lancio: select narx: this build has no NARX trainer (host/narx)\n");
    return host::ExitCode::refused;
  }
  std::vector<dataset::Trial> trials;
  bool loaded = false;
  try {
    dataset::DatasetReader reader(a.data);
    if (rank0) err << reader.report().warning;
    trials = reader.trials();
    loaded = true;
  } catch (const std::exception& e) {
    fmt::print(err, "{}{}\n", who, e.what());
  }
  if (loaded && trials.size() < 2) {
    fmt::print(err, "{}{} has {} readable kept trials; selection needs at least 2\n", who, a.data,
               trials.size());
    loaded = false;
  }
  if (ranks && !ranks->all(loaded)) return host::ExitCode::refused;
  if (!loaded) return host::ExitCode::refused;
  const dataset::Split sp = dataset::split(trials, o.ratio, o.split_seed);
  if (ranks) {
    // Every rank must train on the same trials (a node that reads another file would spoil the search).
    const std::uint64_t mine = detail::data_digest(sp.train, sp.test);
    const bool same = ranks->broadcast(mine) == mine;
    if (!same) fmt::print(err, "{}{} differs from rank 0's\n", who, a.data);
    if (!ranks->all(same)) {
      if (rank0)
        fmt::print(err, "lancio: select: the ranks did not read the same data; nothing was trained\n");
      return host::ExitCode::refused;
    }
  }
  if (rank0) {
    fmt::print(
        err,
        "select {}: {} configurations x {} runs on {} trials ({} train, {} held out), {} jobs{}, seed {}\n",
        a.kind, o.trials, o.repeat, trials.size(), sp.train.size(), sp.test.size(), o.jobs,
        ranks ? fmt::format(" on each of {} MPI ranks", ranks->size()) : std::string(), o.seed);
    if (!o.journal.empty()) keep_journal_on_signals(o.journal);
  }
  Result r;
  try {
    r = run(sp.train, sp.test, o);
  } catch (const detail::StoppedByRank0&) {
    return host::ExitCode::refused;
  } catch (const std::invalid_argument& e) {
    if (rank0) fmt::print(err, "lancio: {}\n", e.what());
    return host::ExitCode::usage;
  } catch (const std::exception& e) {
    fmt::print(err, "{}{}\n", who, e.what());
    return host::ExitCode::refused;
  }
  if (!r.gathered) return host::ExitCode::ok;
  err << r.warning;
  const nlohmann::json j = to_json(r, o);
  if (json)
    out << j.dump(2) << "\n";
  else
    fmt::print(out, "{}", format_leaderboard(r));
  try {
    if (!a.leaderboard.empty()) {
      std::ofstream f(a.leaderboard);
      if (!(f << j.dump(2) << "\n")) throw std::runtime_error("cannot write " + a.leaderboard);
    }
    if (!a.out.empty()) {
      if (!r.best) throw std::runtime_error("no model to save (every run failed)");
      lstm::save_model(a.out, *r.best);
      if (!json)
        fmt::print(out, "best: config {} run {} -> {} (fingerprint {:016x})\n", r.leaderboard.front().index,
                   r.leaderboard.front().best_run, a.out, model::fingerprint(*r.best));
    }
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return host::ExitCode::refused;
  }
  return host::ExitCode::ok;
}

}  // namespace lancio::select
