// `lancio babble --stacks K`: the coordinator (babble_stacks.hpp).
#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fmt/format.h>
#include <fmt/ostream.h>
#include <nlohmann/json.hpp>

#include "internal.hpp"
#include "lancio/common/quote.hpp"
#include "lancio/host/babble_stacks.hpp"
#include "lancio/launch/launch.hpp"

namespace lancio::babble {

namespace fs = std::filesystem;

// ---- trial lists and shards
// -----------------------------------------------------------------------------------
std::vector<std::uint32_t> parse_trial_list(std::string_view text, std::uint32_t trials) {
  std::vector<std::uint32_t> out;
  auto number = [&](std::string_view s, std::string_view item) {
    std::uint32_t v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (s.empty() || ec != std::errc() || end != s.data() + s.size())
      throw std::invalid_argument(fmt::format("--only-trials: {} is not an index or a range A-B",
                                              quote_user_text(std::string(item))));
    if (v >= trials)
      throw std::invalid_argument(
          fmt::format("--only-trials: {} is not a trial of this session (0..{})", v, trials - 1));
    return v;
  };
  std::size_t at = 0;
  while (at <= text.size()) {
    const std::size_t comma = std::min(text.find(',', at), text.size());
    const std::string_view item = text.substr(at, comma - at);
    const std::size_t dash = item.find('-');
    const std::uint32_t a = number(item.substr(0, dash), item);
    const std::uint32_t b = dash == std::string_view::npos ? a : number(item.substr(dash + 1), item);
    if (b < a) throw std::invalid_argument(fmt::format("--only-trials: {} descends", std::string(item)));
    if (!out.empty() && a <= out.back())
      throw std::invalid_argument(fmt::format(
          "--only-trials: {} is not after {} (ascending, each index once)", std::string(item), out.back()));
    for (std::uint32_t i = a; i <= b; ++i) out.push_back(i);
    at = comma + 1;
  }
  return out;
}

std::string format_trial_list(const std::vector<std::uint32_t>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size();) {
    std::size_t j = i;
    while (j + 1 < v.size() && v[j + 1] == v[j] + 1) ++j;
    if (!s.empty()) s += ',';
    s += j == i ? std::to_string(v[i]) : fmt::format("{}-{}", v[i], v[j]);
    i = j + 1;
  }
  return s;
}

std::vector<std::vector<std::uint32_t>> shard_trials(const std::vector<std::uint32_t>& todo, int stacks) {
  const std::size_t n = std::min<std::size_t>(static_cast<std::size_t>(std::max(stacks, 1)), todo.size());
  std::vector<std::vector<std::uint32_t>> shards(n);
  for (std::size_t j = 0; j < todo.size(); ++j) shards[j % n].push_back(todo[j]);
  return shards;
}

std::string stacks_dir(const std::string& dataset) {
  return dataset + ".stacks";
}

// ---- the merge
// ------------------------------------------------------------------------------------------------
OrderedMerge::OrderedMerge(dataset::DatasetWriter& out, std::vector<std::uint32_t> order,
                           std::string throws_path, std::function<bool(std::uint32_t)> expects_line)
    : out_(out),
      order_(std::move(order)),
      throws_path_(std::move(throws_path)),
      expects_line_(std::move(expects_line)) {}

namespace {
bool still_to_merge(const std::vector<std::uint32_t>& order, std::size_t next, std::uint32_t index) {
  return std::binary_search(order.begin() + static_cast<std::ptrdiff_t>(next), order.end(), index);
}
}  // namespace

bool OrderedMerge::offer(dataset::Trial trial) {
  const std::uint32_t i = trial.meta.index;
  if (!still_to_merge(order_, next_, i) || trials_.count(i)) return false;
  trials_.emplace(i, std::move(trial));
  return true;
}

bool OrderedMerge::offer_line(std::uint32_t index, std::string line) {
  if (throws_path_.empty() || !expects_line_ || !expects_line_(index) || lines_seen_.count(index) ||
      !still_to_merge(order_, next_, index))
    return false;
  lines_seen_.insert(index);
  lines_.emplace(index, std::move(line));
  return true;
}

std::optional<std::uint32_t> OrderedMerge::next() const {
  if (next_ >= order_.size()) return std::nullopt;
  return order_[next_];
}

std::vector<dataset::Trial> OrderedMerge::merge(bool lines_final) {
  std::vector<dataset::Trial> done;
  while (next_ < order_.size()) {
    const std::uint32_t i = order_[next_];
    const auto t = trials_.find(i);
    if (t == trials_.end()) break;
    const bool wants_line = !throws_path_.empty() && expects_line_ && expects_line_(i);
    const auto line = lines_.find(i);
    if (wants_line && line == lines_.end() && !lines_final) break;
    out_.append(t->second);  // the record first, then its line: as a one-stack session writes them
    if (line != lines_.end()) {
      detail::append_synced(throws_path_, line->second);
      lines_.erase(line);
    }
    done.push_back(std::move(t->second));
    trials_.erase(t);
    ++next_;
  }
  return done;
}

// ---- the coordinator
// ------------------------------------------------------------------------------------------
namespace {

using Clock = std::chrono::steady_clock;

// A file of JSON lines another process appends to: the complete lines added since the last read.
class LineFollower {
 public:
  explicit LineFollower(std::string path) : path_(std::move(path)) {}
  std::vector<std::string> poll() {
    std::vector<std::string> lines;
    std::ifstream f(path_, std::ios::binary);
    if (!f) return lines;
    f.seekg(static_cast<std::streamoff>(offset_));
    std::string rest((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    std::size_t at = 0;
    for (std::size_t nl; (nl = rest.find('\n', at)) != std::string::npos; at = nl + 1)
      lines.push_back(rest.substr(at, nl + 1 - at));
    offset_ += at;
    return lines;
  }

 private:
  std::string path_;
  std::uint64_t offset_ = 0;
};

// The index of a throws line, or nullopt for one that is not a babble throws record.
std::optional<std::uint32_t> line_index(const std::string& line) {
  try {
    const auto j = nlohmann::json::parse(line);
    if (j.is_object() && j.contains("index") && j["index"].is_number_unsigned())
      return j["index"].get<std::uint32_t>();
  } catch (const nlohmann::json::exception&) {
  }
  return std::nullopt;
}

// One stack's share being run.
struct Worker {
  int k = 0;
  StackCommand command;
  std::vector<std::uint32_t> share;
  std::string part, lines_path, log, out;
  std::unique_ptr<launch::Child> child;  // null until started
  // Whether it ended, as last seen: set only where its files are read after (its last record and line).
  bool ended = false;
  bool reap() { return ended = ended || !child || !child->alive(); }
  std::unique_ptr<dataset::DatasetFollower> follower;
  std::unique_ptr<LineFollower> lines;
};

// Starts a worker in its own process group (a Ctrl-C reaches the coordinator only, which stops the workers
// its own way), dying with the coordinator: its stdout (the --json summary) to w.out, stderr to w.log.
void spawn(Worker& w) {
  std::vector<std::string> argv = w.command.argv;
  argv[0] = launch::command_path(argv[0]);
  w.child = std::make_unique<launch::Child>(launch::ChildOptions{.name = w.command.describe,
                                                                 .argv = std::move(argv),
                                                                 .output_path = w.log,
                                                                 .stdout_path = w.out,
                                                                 .set_env = w.command.set_env,
                                                                 .unset_env = w.command.unset_env,
                                                                 .stop_signal = SIGINT,
                                                                 .whole_group = true});
}

// Stops the workers still running: SIGINT to each group at once (a babble aborts its plan; hil/with-vcan
// stops its guest), SIGKILL to whatever is left after 10 s.
void stop_all(std::vector<Worker>& workers) {
  for (Worker& w : workers)
    if (w.child) w.child->signal_stop();
  const auto deadline = Clock::now() + std::chrono::seconds(10);
  for (Worker& w : workers) {
    if (!w.child) continue;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    w.child->stop(std::max(left, std::chrono::milliseconds(0)));
  }
}

// What a worker's `--json` summary says about its run (zeros when it printed none).
struct WorkerFigures {
  double controller_s = 0, plan_s = 0, recorded_s = 0, kept_s = 0;
  std::size_t retried = 0, truncated = 0;
};
WorkerFigures figures_of(const std::string& path) {
  WorkerFigures f;
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    const auto j = nlohmann::json::parse(ss.str());
    const auto& r = j.at("this_run");
    f.controller_s = r.value("controller_s", 0.0);
    f.plan_s = r.value("plan_steps_s", 0.0);
    f.recorded_s = r.value("recorded_s", 0.0);
    f.kept_s = r.value("kept_s", 0.0);
    f.retried = r.value("retried", std::size_t{0});
    f.truncated = r.value("truncated", std::size_t{0});
  } catch (const nlohmann::json::exception&) {
  }
  return f;
}

// The part files of earlier runs in dir: "part-G-K.lncd", and the highest G.
std::vector<fs::path> part_files(const fs::path& dir, int& highest) {
  std::vector<fs::path> parts;
  highest = 0;
  static const std::regex name(R"(part-([0-9]+)-([0-9]+)\.lncd)");
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    std::smatch m;
    const std::string n = e.path().filename().string();
    if (!std::regex_match(n, m, name)) continue;
    parts.push_back(e.path());
    highest = std::max(highest, std::stoi(m[1].str()));
  }
  std::sort(parts.begin(), parts.end());
  return parts;
}

}  // namespace

SessionResult run_stacks(const StacksOptions& o, const std::function<bool()>& interrupted) {
  if (o.stacks < 1) throw std::invalid_argument("--stacks: at least 1");
  if (!o.command) throw std::invalid_argument("run_stacks: no stack command");
  const auto t0 = Clock::now();
  detail::SessionDataset d = detail::open_session_dataset(o.session);
  dataset::DatasetWriter& writer = *d.writer;
  const std::string description = writer.info().description;
  const GeneratorConfig cfg = o.session.resume ? parse_description(description) : o.session.generator;
  const std::string throws_path = cfg.throws() ? o.session.out + ".throws.jsonl" : "";
  detail::Progress progress(o.session.progress, o.session.progress_tty);

  const fs::path dir = stacks_dir(o.session.out);
  fs::create_directories(dir);
  std::set<std::uint32_t> present(writer.indices().begin(), writer.indices().end());
  std::vector<std::uint32_t> todo;
  for (std::uint32_t i = 0; i < cfg.trials; ++i)
    if (!present.count(i)) todo.push_back(i);

  // Which throws released the ball (a line comes with them): the plan says, from (seed, i).
  std::map<std::uint32_t, bool> releases;
  auto expects_line = [&](std::uint32_t i) {
    if (!cfg.throws()) return false;
    auto it = releases.find(i);
    if (it == releases.end())
      it = releases.emplace(i, make_throw_plan(cfg, make_throw_primitive(cfg, i))->release_step >= 0).first;
    return it->second;
  };
  OrderedMerge merge(writer, todo, throws_path, expects_line);

  // Trials waiting in the part files of an interrupted run.
  int generation = 0;
  std::set<std::uint32_t> from_parts;
  for (const fs::path& part : part_files(dir, generation)) {
    try {
      const dataset::DatasetReader reader(part);
      if (reader.info().description != description || reader.info().dt_us != writer.info().dt_us) {
        progress.line(
            fmt::format("{}: not this session's part file (its header differs): left alone", part.string()));
        continue;
      }
      for (const dataset::Trial& t : reader.all_trials()) {
        const std::uint32_t i = t.meta.index;
        if (merge.offer(t)) from_parts.insert(i);
      }
    } catch (const dataset::DatasetError& e) {
      progress.line(fmt::format("{}: {}: left alone", part.string(), e.what()));
      continue;
    }
    LineFollower lines(part.string() + ".throws.jsonl");
    for (std::string& l : lines.poll())
      if (const auto i = line_index(l)) (void)merge.offer_line(*i, std::move(l));
  }
  std::vector<std::uint32_t> to_run;
  for (const std::uint32_t i : todo)
    if (!from_parts.count(i)) to_run.push_back(i);
  const auto shards = shard_trials(to_run, o.stacks);
  ++generation;

  SessionResult r;
  r.stacks = static_cast<int>(shards.size());
  std::map<std::string, std::size_t> reasons = d.reasons;
  std::string where;
  if (!shards.empty()) where = fmt::format(" on {} stack{}", shards.size(), shards.size() == 1 ? "" : "s");
  if (!from_parts.empty())
    where += fmt::format(", {} of them waiting in the part files of an interrupted run", from_parts.size());
  progress.start(cfg.trials, cfg.trials - todo.size(), d.kept, d.discarded, where);

  std::vector<Worker> workers(shards.size());
  auto finish = [&](host::ExitCode code, std::string message) {
    r.exit_code = code;
    r.message = std::move(message);
    r.trials_in_file = writer.trials_in_file();
    r.kept = progress.kept();
    r.discarded = progress.discarded();
    r.discard_reasons.assign(reasons.begin(), reasons.end());
    for (const Worker& w : workers) {
      const WorkerFigures f = figures_of(w.out);
      r.simulated_s += f.controller_s;
      r.plan_s += f.plan_s;
      r.run_recorded_s += f.recorded_s;
      r.run_kept_s += f.kept_s;
      r.retried += f.retried;
      r.run_truncated += f.truncated;
    }
    r.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    progress.end();
    writer.close();
    if (code == host::ExitCode::ok) {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
    return r;
  };
  auto account = [&](const std::vector<dataset::Trial>& merged) {
    for (const dataset::Trial& t : merged) {
      if (t.meta.kept) {
        ++r.run_kept;
      } else {
        ++r.run_discarded;
        ++reasons[t.meta.reason];
      }
      progress.trial(t);
    }
  };
  account(merge.merge());

  try {
    for (std::size_t k = 0; k < shards.size(); ++k) {
      Worker& w = workers[k];
      w.k = static_cast<int>(k);
      w.share = shards[k];
      const std::string stem = (dir / fmt::format("part-{}-{}.lncd", generation, k)).string();
      w.part = stem;
      w.lines_path = stem + ".throws.jsonl";
      w.log = (dir / fmt::format("stack-{}-{}.log", generation, k)).string();
      w.out = (dir / fmt::format("stack-{}-{}.json", generation, k)).string();
      dataset::DatasetWriter::create(w.part, writer.info(), false).close();
      w.command = o.command(w.k, w.part, format_trial_list(w.share));
      w.follower = std::make_unique<dataset::DatasetFollower>(w.part);
      w.lines = std::make_unique<LineFollower>(w.lines_path);
    }
    for (Worker& w : workers) {
      spawn(w);
      progress.line(fmt::format("{}: {} trials (pid {}, log {})", w.command.describe, w.share.size(),
                                w.child->pid(), w.log));
    }
  } catch (const std::exception& e) {
    stop_all(workers);
    return finish(host::ExitCode::refused, fmt::format("cannot start the stacks: {}", e.what()));
  }

  // Follows every part file and merges in order until every stack ended.
  auto collect = [&](Worker& w) {
    for (dataset::Trial& t : w.follower->poll()) (void)merge.offer(std::move(t));
    for (std::string& l : w.lines->poll())
      if (const auto i = line_index(l)) (void)merge.offer_line(*i, std::move(l));
  };
  std::string failure;
  bool was_interrupted = false;
  try {
    for (;;) {
      for (Worker& w : workers) {
        const bool ended = w.reap();
        collect(w);  // after reaping: an ended stack's last trial and line are read too
        if (!ended || !failure.empty() || w.child->exit_status() == 0) continue;
        failure = fmt::format("{} {}; its log {}:\n{}", w.command.describe, w.child->exit_text(), w.log,
                              w.child->tail(12));
      }
      account(merge.merge());
      if (!failure.empty()) break;
      if (interrupted()) {
        was_interrupted = true;
        break;
      }
      if (std::all_of(workers.begin(), workers.end(), [](const Worker& w) { return w.ended; })) break;
      std::this_thread::sleep_for(std::chrono::duration<double>(o.poll_s));
    }
  } catch (...) {  // the dataset or a part file cannot be written or read
    stop_all(workers);
    throw;
  }
  if (!failure.empty() || was_interrupted) {
    stop_all(workers);
    for (Worker& w : workers) collect(w);
    account(merge.merge());
    const std::string kept = fmt::format(
        "{} trials in {} (in trial order); the part files in {} hold {} more; `lancio babble "
        "--resume --stacks K` goes on from there",
        writer.trials_in_file(), o.session.out, dir.string(), merge.waiting());
    if (was_interrupted) return finish(host::ExitCode::interrupted, kept);
    return finish(host::ExitCode::refused, failure + kept);
  }
  // Every stack ended well: what is left must merge now, the lines that never came included.
  for (Worker& w : workers) {
    // A damaged record the follower could not pass: read the part whole once.
    const dataset::DatasetReader reader(w.part);
    for (const dataset::Trial& t : reader.all_trials()) (void)merge.offer(t);
  }
  account(merge.merge(true));
  if (merge.next()) {
    const std::set<std::uint32_t> written(writer.indices().begin(), writer.indices().end());
    std::vector<std::uint32_t> lost;
    for (const std::uint32_t i : todo)
      if (!written.count(i)) lost.push_back(i);
    return finish(host::ExitCode::refused,
                  fmt::format("the stacks ended without trial(s) {} (see their logs in {}); {} trials in {}; "
                              "`--resume --stacks K` runs the rest",
                              format_trial_list(lost), dir.string(), writer.trials_in_file(), o.session.out));
  }
  return finish(host::ExitCode::ok, "");
}

}  // namespace lancio::babble
