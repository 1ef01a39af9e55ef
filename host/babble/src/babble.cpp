// `lancio babble`: the session against lancio-rt and the subcommand (babble.hpp).
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fmt/core.h>
#include <fmt/format.h>
#include <fmt/ostream.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "lancio/common/quote.hpp"
#include "lancio/host/babble.hpp"
#include "lancio/host/babble_stacks.hpp"

#include "internal.hpp"
#include "lancio/config/rt_config_file.hpp"
#include "lancio/host/planio.hpp"

namespace lancio::babble {

namespace {

using Clock = std::chrono::steady_clock;
using command::Type;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::string_view state_of(const command::StatusInfo& s) {
  return command::text_of(s.state_name);
}

// Why a session stops (exit 1) with the dataset kept as it is.
struct Stop : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Session {
 public:
  Session(const SessionOptions& o, const host::Endpoint& endpoint, const std::function<bool()>& interrupted)
      : o_(o),
        cfg_(o.generator),
        limits_(limits_of(o.generator, o.zone_margin_m, o.lookahead_s)),
        interrupted_(interrupted),
        c_(endpoint),
        progress_(o.progress, o.progress_tty) {
    limits_.zone_y_min = o.zone_y_min;
    limits_.zone_y_max = o.zone_y_max;
    if (o.generator.throws()) throws_path_ = o.out + ".throws.jsonl";
  }

  SessionResult run(dataset::DatasetWriter& writer, std::size_t kept0, std::size_t discarded0,
                    std::map<std::string, std::size_t> reasons) {
    SessionResult r;
    r.kept = kept0;
    r.discarded = discarded0;
    const auto subscribed = c_.request(Type::subscribe);
    if (!subscribed.accepted()) throw Stop("telemetry subscription refused: " + subscribed.reason);

    std::set<std::uint32_t> present(writer.indices().begin(), writer.indices().end());
    std::vector<std::uint32_t> todo;
    for (std::uint32_t i = 0; i < cfg_.trials; ++i)
      if (!present.count(i)) todo.push_back(i);
    std::size_t total = cfg_.trials;
    if (!o_.only.empty()) {  // a share of a --stacks session: its trials only
      const std::set<std::uint32_t> only(o_.only.begin(), o_.only.end());
      std::erase_if(todo, [&](std::uint32_t i) { return !only.count(i); });
      total = only.size();
    }
    kept_ = kept0;
    discarded_ = discarded0;
    t0_ = Clock::now();
    first_tick_ = last_tick_ = subscribed.status.tick;
    auto finish = [&](host::ExitCode code, std::string message) {
      r.exit_code = code;
      r.message = std::move(message);
      r.trials_in_file = writer.trials_in_file();
      r.kept = kept_;
      r.discarded = discarded_;
      r.run_kept = run_kept_;
      r.run_discarded = run_discarded_;
      r.retried = retried_;
      r.run_truncated = truncated_;
      r.run_recorded_s = recorded_s_;
      r.run_kept_s = kept_s_;
      r.wall_s = seconds_since(t0_);
      r.plan_s = static_cast<double>(simulated_ticks_) * cfg_.dt_us * 1e-6;
      r.simulated_s = static_cast<double>(last_tick_ - first_tick_) * cfg_.dt_us * 1e-6;
      r.discard_reasons.assign(reasons.begin(), reasons.end());
      progress_.end();
      return r;
    };
    progress_.start(total, total - todo.size(), kept0, discarded0);
    try {
      for (const std::uint32_t i : todo) {
        int attempts = 0;
        for (;;) {
          Outcome out = run_trial(i);
          if (out.kind == Outcome::interrupted) return finish(host::ExitCode::interrupted, "interrupted");
          if (out.kind == Outcome::retry) {
            ++retried_;
            line(fmt::format("trial {}: {}: running it again", i, out.why));
            if (++attempts > o_.retries)
              throw Stop(fmt::format("trial {}: {} ({} runs)", i, out.why, attempts));
            continue;
          }
          auto& t = out.assembler->trial();
          const double dt = cfg_.dt_us * 1e-6;
          recorded_s_ += static_cast<double>(t.steps.size()) * dt;
          if (out.kind == Outcome::discard) {
            const auto margin = static_cast<std::size_t>(std::lround(std::max(0.0, o_.keep_before_s) / dt));
            const auto minimum = static_cast<std::size_t>(std::lround(o_.keep_min_s / dt));
            if (o_.keep_before_s >= 0 && t.steps.size() >= margin + std::max<std::size_t>(minimum, 2)) {
              t.steps.resize(t.steps.size() - margin);
              t.meta.kept = true;
              t.meta.reason =
                  fmt::format("truncated {:.2f} s before it was interrupted: {}", o_.keep_before_s, out.why);
              ++truncated_;
            } else {
              t.meta.kept = false;
              t.meta.reason = out.why;
            }
          }
          if (t.meta.kept) kept_s_ += static_cast<double>(t.steps.size()) * dt;
          writer.append(t);
          record_throw(out, i);
          if (t.meta.kept) {
            ++kept_, ++run_kept_;
          } else {
            ++discarded_, ++run_discarded_;
            ++reasons[t.meta.reason];
          }
          progress_.trial(t);
          break;
        }
      }
    } catch (const Stop& e) {
      return finish(host::ExitCode::refused, e.what());
    }
    return finish(host::ExitCode::ok, "");
  }

 private:
  struct Outcome {
    enum Kind { keep, discard, retry, interrupted } kind = keep;
    std::string why;
    std::unique_ptr<TrialAssembler> assembler;
    int release_step = -1;  // the plan's (throws regime), -1: no hand-open
    // A released ball as the telemetry saw it (lancio-sim's BALL frames; a robot has none): the first tick it
    // flew, the palm then, and where it landed.
    std::optional<std::uint64_t> flying_tick;
    std::array<double, 3> palm_at_release{}, landing{};
    bool landed = false;
  };

  // After a released trial's last step: follows the telemetry until the ball lands (at most 2 s), noting when
  // it flew and where it came down. The records before the trial's end are already in the assembler.
  void follow_ball(Outcome& out) {
    auto last = Clock::now();
    for (int n = 0; n < 400 && !out.landed;) {
      const auto t = c_.next_telemetry(std::chrono::milliseconds(50));
      if (!t) {
        if (seconds_since(last) > 2.0) return;
        continue;
      }
      last = Clock::now();
      ++n;
      last_tick_ = t->tick;
      dropped_ = t->dropped;
      if (t->ball_state == static_cast<std::uint8_t>(can::BallState::flying) && !out.flying_tick) {
        out.flying_tick = t->tick;
        out.palm_at_release = t->measured_palm;
      }
      if (t->ball_state == static_cast<std::uint8_t>(can::BallState::landed)) {
        out.landed = true;
        out.landing = t->ball;
      }
    }
  }

  void record_throw(const Outcome& out, std::uint32_t index) {
    if (out.release_step < 0 || throws_path_.empty()) return;
    nlohmann::json j;
    j["index"] = index;
    j["release_step"] = out.release_step;
    j["flying_tick"] = out.flying_tick ? nlohmann::json(*out.flying_tick) : nlohmann::json(nullptr);
    // Ticks after the trial's step 0: what a run reproduces (lancio-rt's tick counter differs between runs).
    j["flying_step"] = out.flying_tick && out.assembler && out.assembler->first_tick() != 0
                           ? nlohmann::json(*out.flying_tick - out.assembler->first_tick())
                           : nlohmann::json(nullptr);
    j["palm_at_release"] = out.flying_tick ? nlohmann::json(out.palm_at_release) : nlohmann::json(nullptr);
    j["landing"] = out.landed ? nlohmann::json(out.landing) : nlohmann::json(nullptr);
    // Appended and synced like the dataset's records: nothing recorded is lost to a crash.
    try {
      detail::append_synced(throws_path_, j.dump() + "\n");
    } catch (const std::runtime_error& e) {
      throw Stop(e.what());
    }
  }

  // lancio-rt ready or holding, no fault latched; a fault is reset. Throws Stop when it cannot be.
  command::StatusInfo make_ready() {
    const auto t0 = Clock::now();
    bool reset_sent = false, waiting_said = false;
    std::uint64_t last_tick = 0;
    auto tick_seen = Clock::now();
    for (;;) {
      const auto a = c_.request(Type::status);
      const auto& s = a.status;
      const std::string_view state = state_of(s);
      if (state == "ready" || state == "holding") {
        first_ready_ = false;
        return s;
      }
      if (s.tick != last_tick) last_tick = s.tick, tick_seen = Clock::now();
      if (seconds_since(tick_seen) > o_.stall_timeout_s)
        throw Stop(fmt::format("lancio-rt's loop is not ticking (state {}, tick {})", state, s.tick));
      if (state == "stopped") throw Stop("lancio-rt is stopping");
      if (state == "fault") {
        if (reset_sent && seconds_since(t0) > 1.0) {
          // Reset re-latched the fault: the cause persists (e.g. the arm held outside the safety zone).
          throw Stop(fmt::format(
              "lancio-rt faults again after reset: {}: {} (bring the arm back, restart lancio-rt, "
              "then `lancio babble --resume`)",
              command::text_of(s.fault_name), command::text_of(s.fault_reason)));
        }
        if (!reset_sent) {
          line(fmt::format("lancio-rt fault {}: {}: reset", command::text_of(s.fault_name),
                           command::text_of(s.fault_reason)));
          const auto rr = c_.request(Type::reset);
          if (!rr.accepted()) throw Stop("reset refused: " + rr.reason);
          reset_sent = true;
        }
      } else if (state == "running" && !waiting_said && (first_ready_ || seconds_since(t0) > 2.0)) {
        line("lancio-rt is running a plan: waiting for it to end");
        waiting_said = true;
      }
      if (interrupted_()) return s;
      drain(std::chrono::milliseconds(20));
    }
  }

  // Consumes the telemetry that arrived (waiting up to `wait` for the first), keeping the latest dropped
  // count.
  void drain(std::chrono::milliseconds wait) {
    auto t = c_.next_telemetry(wait);
    while (t) {
      dropped_ = t->dropped;
      last_tick_ = t->tick;
      t = c_.next_telemetry(std::chrono::milliseconds(0));
    }
  }

  Outcome run_trial(std::uint32_t index) {
    Outcome out;
    std::unique_ptr<plan::Plan> p;
    std::uint64_t trial_seed_value = 0;
    int shapes_or_sinusoids = 0;
    if (cfg_.throws()) {
      const throwing::Primitive prim = make_throw_primitive(cfg_, index);
      p = make_throw_plan(cfg_, prim);
      trial_seed_value = trial_seed(cfg_.seed, index);
      shapes_or_sinusoids = prim.shapes();
    } else {
      const TrialReference ref = make_reference(cfg_, index);
      p = make_plan(cfg_, ref);
      trial_seed_value = ref.seed;
      shapes_or_sinusoids = ref.sinusoids;
    }
    const auto bytes = host::serialize_plan(*p);
    make_ready();
    if (interrupted_()) {
      out.kind = Outcome::interrupted;
      return out;
    }
    drain(std::chrono::milliseconds(1));
    const auto up = c_.upload(bytes);
    if (!up.accepted()) {
      if (state_of(up.status) == "fault" || state_of(up.status) == "running") {
        out.kind = Outcome::retry;
        out.why = "upload refused: " + up.reason;
        return out;
      }
      throw Stop(fmt::format("trial {}: lancio-rt refused the plan: {}", index, up.reason));
    }
    const auto st = c_.request(Type::start);
    if (!st.accepted()) {
      out.kind = Outcome::retry;
      out.why = "start refused: " + st.reason;
      return out;
    }
    dataset::TrialMeta meta;
    meta.index = index;
    meta.seed = trial_seed_value;
    meta.sinusoids = static_cast<std::uint8_t>(shapes_or_sinusoids);  // throws: the burst's shapes
    meta.modes = p->modes;
    out.assembler = std::make_unique<TrialAssembler>(meta, p->steps, limits_, st.status.tick, dropped_);
    out.release_step = p->release_step;
    TrialAssembler& a = *out.assembler;

    auto last_record = Clock::now();
    auto abort_plan = [&] {
      const auto ab = c_.request(Type::abort);
      (void)ab;
    };
    auto account = [&] {
      if (a.first_tick() != 0) simulated_ticks_ += a.last_tick() - a.first_tick() + 1;
    };
    for (;;) {
      if (interrupted_()) {
        abort_plan();
        out.kind = Outcome::interrupted;
        return out;
      }
      const auto t = c_.next_telemetry(std::chrono::milliseconds(50));
      if (!t) {
        if (seconds_since(last_record) > o_.stall_timeout_s)
          throw Stop(fmt::format("no telemetry from lancio-rt for {:.0f} s", o_.stall_timeout_s));
        continue;
      }
      last_record = Clock::now();
      last_tick_ = t->tick;
      const auto v = a.feed(*t);
      dropped_ = t->dropped;
      // This trial's ball: from its step 0 on (a ball of the trial before may still be in the air during the
      // setup move, and records from before the start still arrive).
      if (t->ball_state == static_cast<std::uint8_t>(can::BallState::flying) && !out.flying_tick &&
          a.first_tick() != 0 && t->tick >= a.first_tick()) {
        out.flying_tick = t->tick;
        out.palm_at_release = t->measured_palm;
      }
      switch (v) {
        case TrialAssembler::Verdict::pending:
          continue;
        case TrialAssembler::Verdict::complete:
          account();
          out.kind = Outcome::keep;
          if (out.release_step >= 0) follow_ball(out);
          return out;
        case TrialAssembler::Verdict::discard:
          abort_plan();
          account();
          out.kind = Outcome::discard;
          out.why = a.reason();
          return out;
        case TrialAssembler::Verdict::lost:
        case TrialAssembler::Verdict::ended_early:
          abort_plan();
          out.kind = Outcome::retry;
          out.why = a.reason();
          return out;
        case TrialAssembler::Verdict::fault: {
          const auto s = c_.request(Type::status).status;
          const std::string name(command::text_of(s.fault_name));
          const std::string why(command::text_of(s.fault_reason));
          account();
          if (auto reason = classify_fault(name, why, s.measured_palm, limits_)) {
            out.kind = Outcome::discard;
            out.why = *reason;
            line(fmt::format("trial {}: lancio-rt fault {}: {}", index, name, why));
            return out;
          }
          out.kind = Outcome::retry;
          out.why = fmt::format("lancio-rt fault {}: {}", name, why);
          return out;
        }
      }
    }
  }

  void line(const std::string& text) { progress_.line(text); }

  const SessionOptions& o_;
  const GeneratorConfig& cfg_;
  Limits limits_;
  const std::function<bool()>& interrupted_;
  host::Connection c_;
  std::uint64_t dropped_ = 0;
  std::uint64_t simulated_ticks_ = 0;             // ticks of plan steps recorded this run
  std::uint64_t first_tick_ = 0, last_tick_ = 0;  // lancio-rt's ticks at the start and the last record
  std::size_t kept_ = 0, discarded_ = 0, run_kept_ = 0, run_discarded_ = 0, retried_ = 0;
  std::size_t truncated_ = 0;
  double recorded_s_ = 0, kept_s_ = 0;
  Clock::time_point t0_;
  detail::Progress progress_;
  bool first_ready_ = true;  // the session's first make_ready: a running plan there is someone else's
  std::string
      throws_path_;  // the throws regime's released balls, one JSON line per trial (DATASET.throws.jsonl)
};

}  // namespace

namespace detail {
SessionDataset open_session_dataset(const SessionOptions& o) {
  check(o.generator);
  if (!(o.zone_margin_m >= 0)) throw std::invalid_argument("--zone-margin-m: must be >= 0");
  if (!(o.lookahead_s >= 0)) throw std::invalid_argument("--lookahead: must be >= 0");
  SessionDataset d;
  if (o.resume) {
    // The writer cuts a torn last record (only that: unreadable records stay, every readable one is kept, and
    // the trials that were in unreadable records are run again); then count what the file holds.
    dataset::ReadReport rep;
    d.writer = std::make_unique<dataset::DatasetWriter>(dataset::DatasetWriter::resume(o.out, &rep));
    if (o.progress) *o.progress << rep.warning;
    const dataset::DatasetReader reader(o.out);
    for (const auto& t : reader.all_trials()) {
      if (t.meta.kept) {
        ++d.kept;
      } else {
        ++d.discarded;
        ++d.reasons[t.meta.reason];
      }
    }
  } else {
    dataset::DatasetInfo info;
    info.dt_us = o.generator.dt_us;
    info.description = describe(o.generator);
    d.writer = std::make_unique<dataset::DatasetWriter>(dataset::DatasetWriter::create(o.out, info, false));
  }
  return d;
}
}  // namespace detail

SessionResult run_session(const SessionOptions& o, const host::Endpoint& endpoint,
                          const std::function<bool()>& interrupted) {
  detail::SessionDataset d = detail::open_session_dataset(o);
  if (o.resume && o.only.empty() && o.progress && std::filesystem::exists(stacks_dir(o.out)))
    *o.progress << fmt::format(
        "babble: note: {} holds trials of an interrupted --stacks run; `--resume --stacks K` uses them, this "
        "run does not\n",
        stacks_dir(o.out));
  Session s(o, endpoint, interrupted);
  return s.run(*d.writer, d.kept, d.discarded, std::move(d.reasons));
}

// ---- CLI
// ----------------------------------------------------------------------------------------------------------

namespace {
std::atomic<bool> g_sigint{false};
extern "C" void babble_on_sigint(int) {
  g_sigint.store(true);
}

std::array<double, kTorqueShoulderJoints> parse_offsets(const std::string& text) {
  std::array<double, kTorqueShoulderJoints> v{};
  std::stringstream ss(text);
  std::string item;
  int n = 0;
  while (std::getline(ss, item, ',')) {
    if (n >= kTorqueShoulderJoints)
      throw std::invalid_argument("--torque-offset-nm: 3 values (joints 0,1,2)");
    std::size_t used = 0;
    try {
      v[static_cast<std::size_t>(n)] = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0) throw std::invalid_argument("--torque-offset-nm: not a number: " + quote_user_text(item));
    ++n;
  }
  if (n != kTorqueShoulderJoints) throw std::invalid_argument("--torque-offset-nm: 3 values (joints 0,1,2)");
  return v;
}
}  // namespace

CLI::App* add_babble(host::Commands& commands, BabbleArgs& a) {
  SessionOptions& s = a.session;
  GeneratorConfig& g = s.generator;
  auto* b = commands.add(
      commands.root(), "babble",
      "motor babbling: one plan per trial run by lancio-rt (sums of n random sinusoids per joint), the "
      "telemetry "
      "recorded into a crash-safe dataset; trials that leave the safety zone or near a joint limit are "
      "discarded",
      [&a](const host::Context& c) { return run_babble(a, c.endpoint(), c.json, c.out, c.err); });
  b->add_option("--out", s.out, "dataset file to write (LNCD)")->required();
  auto gen = [&](CLI::Option* opt, const char* field) {
    a.generator_options.emplace_back(opt, field);
    return opt;
  };
  gen(b->add_option("--trials", g.trials, "trials in the session (default 500)")
          ->check(CLI::Range(1, 1000000)),
      "trials");
  gen(b->add_option("--seed", g.seed, "session seed: trial i's plan depends on (seed, i) only (default 1)"),
      "seed");
  gen(b->add_option("--steps", g.steps, "steps of 10 ms per trial (default 500 = 5 s)")
          ->check(CLI::Range(1, plan::kMaxSteps)),
      "steps");
  gen(b->add_option("--max-amplitude-deg-s", g.max_amplitude_deg_s,
                    "velocity joints: bound of the sum of the sinusoids' amplitudes, deg/s (default 30)")
          ->check(CLI::Range(0.001, 100.0)),
      "max_amplitude_deg_s");
  gen(b->add_option("--max-amplitude-nm", g.max_amplitude_nm,
                    "torque joints: bound of the sum of the amplitudes, Nm (default 1)")
          ->check(CLI::Range(0.001, 8.0)),
      "max_amplitude_nm");
  gen(b->add_option("--freq-min", g.freq_min_hz, "lowest sinusoid frequency, Hz (default 0.5)")
          ->check(CLI::PositiveNumber),
      "freq_min_hz");
  gen(b->add_option("--freq-max", g.freq_max_hz, "highest sinusoid frequency, Hz (default 2)")
          ->check(CLI::PositiveNumber),
      "freq_max_hz");
  gen(b->add_flag("--torque-shoulders", g.torque_shoulders,
                  "torque mode (Nm) on the shoulder joints 0-2, velocity on 3-6 (the thesis's mixed mode)"),
      "torque_shoulders");
  gen(b->add_option("--torque-offset-nm", a.torque_offset_text,
                    "with --torque-shoulders: the holding torques of joints 0,1,2 added to their references "
                    "(default 0,0,0)"),
      "torque_offset_nm");
  gen(b->add_option("--joint-margin-deg", g.joint_margin_deg,
                    "interrupt a trial when a joint comes this close to its soft limit, deg (default 5)")
          ->check(CLI::Range(0.0, 45.0)),
      "joint_margin_deg");
  gen(b->add_option("--regime", g.regime,
                    "sinusoids (the thesis's babbling) or throws (fast bursts from run-up postures, some "
                    "with the ball "
                    "released; its landings in DATASET.throws.jsonl)")
          ->check(CLI::IsMember({"sinusoids", "throws"})),
      "regime");
  gen(b->add_option("--throw-speed", a.throw_speed_text,
                    "throws: the first burst shape's peak as a share of each joint's speed limit, MIN,MAX "
                    "(default 0.5,1)"),
      "throw_speed");
  gen(b->add_option(
           "--throw-runup-deg", g.throw_runup_deg,
           "throws: run-up postures within this of the setup posture, deg (wrists a third; default 35)")
          ->check(CLI::Range(0.0, 90.0)),
      "throw_runup_deg");
  gen(b->add_option("--throw-shapes", g.throw_max_shapes,
                    "throws: at most this many burst shapes (1..4, default 3)")
          ->check(CLI::Range(1, 4)),
      "throw_max_shapes");
  gen(b->add_option("--throw-release", g.throw_release,
                    "throws: share of the trials that release the ball (default 0.5)")
          ->check(CLI::Range(0.0, 1.0)),
      "throw_release");
  b->add_option(
      "--config", a.config_path,
      "lancio-rt's TOML configuration (validated as lancio-rt does): the setup posture, soft limits, command "
      "limits and safety zone the trials are made for (default: lancio-rt's defaults)");
  b->add_option(
       "--zone-margin-m", s.zone_margin_m,
       "interrupt a trial when the palm comes this close to the safety zone's Y bounds, m (default 0.02)")
      ->check(CLI::Range(0.0, 0.1));
  a.lookahead_option =
      b->add_option("--lookahead", s.lookahead_s,
                    "the palm and joints extrapolated this far (s) by their velocity must stay out of "
                    "the margins too (default 0.2; throws 0.02)")
          ->check(CLI::Range(0.0, 1.0));
  b->add_option(
       "--keep-before-s", s.keep_before_s,
       "an interrupted trial keeps its steps up to this long before the interruption as a shorter kept trial "
       "(default 0.2; -1: discard it whole, as the thesis)")
      ->check(CLI::Range(-1.0, 5.0));
  b->add_option("--keep-min-s", s.keep_min_s, "... when at least this much remains (default 0.5)")
      ->check(CLI::Range(0.02, 60.0));
  b->add_option("--retries", s.retries,
                "runs of a trial again after a fault that is not its doing (default 2)")
      ->check(CLI::Range(0, 100));
  b->add_flag("--resume", s.resume, "continue the dataset's session (its parameters) up to --trials");
  b->add_flag("--quiet", a.quiet, "no progress on stderr");
  auto* many = "Several stacks (HIL: lancio-sim + lancio-rt pairs of its own)";
  b->add_option(
       "--stacks", a.stacks,
       "run the session on K stacks of its own at once, each lancio-sim + lancio-rt in lockstep on a "
       "bus of its own with --sim-reset; the trials go into --out in trial order, the same records "
       "as on one stack (K >= 1)")
      ->check(CLI::Range(1, 64))
      ->group(many);
  b->add_option("--stack-wrapper", a.stack_wrapper,
                "run each stack through this program, e.g. hil/with-vcan (a bus of its own per stack: a "
                "user-mode Linux guest where the kernel has no CAN); without it the stacks run here, on the "
                "interfaces of --stack-can")
      ->group(many);
  b->add_option("--stack-can", a.stack_cans,
                "the stacks' CAN interfaces, one per stack (default $LANCIO_CAN then $LANCIO_CAN_EXTRA, as "
                "hil/with-vcan makes them; with --stack-wrapper vcan0, vcan1, ... when they are fewer)")
      ->delimiter(',')
      ->group(many);
  b->add_option("--profile", a.profile, "the stacks' lancio-sim profile: ideal | icub (default ideal)")
      ->check(CLI::IsMember({"ideal", "icub"}))
      ->group(many);
  b->add_option("--sim-seed", a.sim_seed,
                "the stacks' lancio-sim seed (default 1: the same arm on every stack)")
      ->group(many);
  b->add_option("--sim", a.sim_path, "lancio-sim binary (default: as `lancio stack` finds it)")->group(many);
  b->add_option("--rt", a.rt_path, "lancio-rt binary (default: as `lancio stack` finds it)")->group(many);
  b->add_option("--logs", a.logs_dir,
                "where each stack's lancio-sim and lancio-rt output goes (default inside DATASET.stacks, "
                "removed once every trial is merged)")
      ->group(many);
  b->add_option("--only-trials", a.only_trials_text,
                "run only these trial indices of the session, e.g. 0,2,5-9 (what --stacks gives each stack)")
      ->group(many);
  return b;
}

namespace {
// The command of stack k of `--stacks`: `[WRAPPER] lancio stack --sim-reset --can IF ... -- lancio --json
// babble --out PART --resume --only-trials LIST ...` (babble_stacks.hpp), this very lancio binary on both
// sides. The session options are passed as the numbers this run uses, so every stack runs the same session.
std::function<StackCommand(int, const std::string&, const std::string&)> stack_command(
    const BabbleArgs& a, const SessionOptions& o) {
  std::error_code ec;
  std::string self = std::filesystem::read_symlink("/proc/self/exe", ec).string();
  if (ec || self.empty())
    throw std::invalid_argument("--stacks: cannot find this lancio binary (/proc/self/exe)");
  std::vector<std::string> cans = a.stack_cans;
  if (cans.empty()) {
    const char* can = std::getenv("LANCIO_CAN");
    cans.push_back(can && *can ? can : "vcan0");
    if (const char* extra = std::getenv("LANCIO_CAN_EXTRA")) {
      std::istringstream in(extra);
      for (std::string n; in >> n;) cans.push_back(n);
    }
  }
  if (!a.stack_wrapper.empty())
    for (int n = 0; static_cast<int>(cans.size()) < a.stacks; ++n)
      if (std::find(cans.begin(), cans.end(), fmt::format("vcan{}", n)) == cans.end())
        cans.push_back(fmt::format("vcan{}", n));
  if (static_cast<int>(cans.size()) < a.stacks)
    throw std::invalid_argument(
        fmt::format("--stacks {}: {} CAN interface(s) ({}) for {} stacks: run it under hil/with-vcan with "
                    "LANCIO_CAN_EXTRA=\"vcan1 ...\", give --stack-can, or --stack-wrapper hil/with-vcan (a "
                    "bus per stack)",
                    a.stacks, cans.size(), fmt::join(cans, ","), a.stacks));
  std::string config;
  if (!a.config_path.empty()) config = std::filesystem::absolute(a.config_path).string();
  const std::string wrapper = a.stack_wrapper, logs = a.logs_dir, profile = a.profile, sim = a.sim_path,
                    rt = a.rt_path;
  const std::uint64_t sim_seed = a.sim_seed;
  const SessionOptions so = o;
  return [=](int k, const std::string& part, const std::string& list) {
    StackCommand c;
    const std::string can = cans[static_cast<std::size_t>(k)];
    const std::string stem = std::filesystem::path(part).stem().string();  // part-G-K
    const std::string stack_logs = logs.empty()
                                       ? std::filesystem::path(part).replace_extension("").string() + "-logs"
                                       : (std::filesystem::path(logs) / stem).string();
    if (!wrapper.empty()) c.argv.push_back(wrapper);
    c.argv.insert(c.argv.end(), {self, "stack", "--profile", profile, "--seed", std::to_string(sim_seed),
                                 "--can", can, "--sim-reset", "--logs", stack_logs, "--quiet"});
    if (!sim.empty()) c.argv.insert(c.argv.end(), {"--sim", std::filesystem::absolute(sim).string()});
    if (!rt.empty()) c.argv.insert(c.argv.end(), {"--rt", std::filesystem::absolute(rt).string()});
    if (!config.empty()) c.argv.insert(c.argv.end(), {"--config", config});
    c.argv.insert(c.argv.end(), {"--", self, "--json", "babble", "--out", part, "--resume", "--only-trials",
                                 list, "--zone-margin-m", fmt::format("{}", so.zone_margin_m), "--lookahead",
                                 fmt::format("{}", so.lookahead_s), "--keep-before-s",
                                 fmt::format("{}", so.keep_before_s), "--keep-min-s",
                                 fmt::format("{}", so.keep_min_s), "--retries", std::to_string(so.retries)});
    if (!config.empty()) c.argv.insert(c.argv.end(), {"--config", config});
    c.set_env.emplace_back("LANCIO_CAN", can);
    c.unset_env.push_back("LANCIO_CAN_EXTRA");
    c.unset_env.push_back("LANCIO_SOCKET");
    // The coordinator watches its stacks: no with-vcan timeout unless one was asked for.
    if (std::getenv("LANCIO_VCAN_TIMEOUT") == nullptr) c.set_env.emplace_back("LANCIO_VCAN_TIMEOUT", "0");
    c.describe = fmt::format("stack {} on {}{}", k, can, wrapper.empty() ? "" : " (" + wrapper + ")");
    return c;
  };
}

// The trials' commands stay within lancio-rt's command limits, or it would refuse every plan: the amplitudes'
// sum (velocity joints) or the offset plus it (torque joints) bound |command|.
void check_command_limits(const GeneratorConfig& g, const rt::RtConfig& c) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const auto js = static_cast<std::size_t>(j);
    if (g.mode(j) == plan::JointMode::velocity && g.max_amplitude_deg_s > c.max_velocity_deg_s[js])
      throw std::invalid_argument(
          fmt::format("--max-amplitude-deg-s {} exceeds joint {}'s command limit {} deg/s "
                      "(arm.max_velocity_deg_s): lancio-rt "
                      "would refuse the plans",
                      g.max_amplitude_deg_s, j, c.max_velocity_deg_s[js]));
    if (g.mode(j) == plan::JointMode::torque &&
        g.max_amplitude_nm + std::fabs(g.torque_offset_nm[js]) > c.max_torque_nm[js])
      throw std::invalid_argument(fmt::format(
          "--max-amplitude-nm {} with --torque-offset-nm {} exceeds joint {}'s command limit {} Nm "
          "(arm.max_torque_nm): lancio-rt would refuse the plans",
          g.max_amplitude_nm, g.torque_offset_nm[js], j, c.max_torque_nm[js]));
  }
}

// On --resume: the file's generator parameters, checked against the options given explicitly.
GeneratorConfig resumed_config(const BabbleArgs& a, const GeneratorConfig& given) {
  const dataset::DatasetReader reader(a.session.out);
  GeneratorConfig file = parse_description(reader.info().description);
  for (const auto& [opt, field] : a.generator_options) {
    if (opt->count() == 0) continue;
    bool same = true;
    if (field == "trials")
      same = given.trials == file.trials;
    else if (field == "seed")
      same = given.seed == file.seed;
    else if (field == "steps")
      same = given.steps == file.steps;
    else if (field == "max_amplitude_deg_s")
      same = given.max_amplitude_deg_s == file.max_amplitude_deg_s;
    else if (field == "max_amplitude_nm")
      same = given.max_amplitude_nm == file.max_amplitude_nm;
    else if (field == "freq_min_hz")
      same = given.freq_min_hz == file.freq_min_hz;
    else if (field == "freq_max_hz")
      same = given.freq_max_hz == file.freq_max_hz;
    else if (field == "torque_shoulders")
      same = given.torque_shoulders == file.torque_shoulders;
    else if (field == "torque_offset_nm")
      same = given.torque_offset_nm == file.torque_offset_nm;
    else if (field == "joint_margin_deg")
      same = given.joint_margin_deg == file.joint_margin_deg;
    else if (field == "regime")
      same = given.regime == file.regime;
    else if (field == "throw_speed")
      same = given.throw_speed_min == file.throw_speed_min && given.throw_speed_max == file.throw_speed_max;
    else if (field == "throw_runup_deg")
      same = given.throw_runup_deg == file.throw_runup_deg;
    else if (field == "throw_max_shapes")
      same = given.throw_max_shapes == file.throw_max_shapes;
    else if (field == "throw_release")
      same = given.throw_release == file.throw_release;
    if (!same)
      throw std::invalid_argument(
          fmt::format("--resume: {} differs from the dataset's session ({}): resume continues "
                      "that session; start a new dataset to change it",
                      opt->get_name(), nlohmann::json::parse(describe(file)).at(field).dump()));
  }
  return file;
}
}  // namespace

host::ExitCode run_babble(BabbleArgs& a, const host::Endpoint& endpoint, bool json, std::ostream& out,
                          std::ostream& err) {
  SessionOptions o = a.session;
  rt::RtConfig controller;  // what lancio-rt enforces: its --config file, or its defaults
  try {
    if (!a.config_path.empty()) controller = config::load(a.config_path).controller;
    o.generator.setup_deg = controller.setup_deg;
    o.generator.soft_min_deg = controller.soft_min_deg;
    o.generator.soft_max_deg = controller.soft_max_deg;
    o.zone_y_min = controller.zone_y_min;
    o.zone_y_max = controller.zone_y_max;
    if (!a.torque_offset_text.empty()) o.generator.torque_offset_nm = parse_offsets(a.torque_offset_text);
    o.generator.max_velocity_deg_s = controller.max_velocity_deg_s;
    o.generator.release_delay_mean_s = controller.release_delay_mean_s;
    if (!a.throw_speed_text.empty()) {
      double lo = 0, hi = 0;
      char comma = 0;
      std::istringstream in(a.throw_speed_text);
      if (!(in >> lo >> comma >> hi) || comma != ',' || !in.eof())
        throw std::invalid_argument("--throw-speed: expected MIN,MAX (shares of the speed limits), got " +
                                    quote_user_text(a.throw_speed_text));
      o.generator.throw_speed_min = lo;
      o.generator.throw_speed_max = hi;
    }
    // Throws are fast: extrapolating the palm by its speed over 0.2 s would interrupt every burst.
    // lancio-rt's own zone and joint supervision still stops one that leaves.
    if (o.generator.throws() && a.lookahead_option != nullptr && a.lookahead_option->count() == 0)
      o.lookahead_s = 0.02;
    if (o.resume) {
      const GeneratorConfig given = o.generator;
      o.generator = resumed_config(a, o.generator);
      if (!a.config_path.empty() &&
          (o.generator.setup_deg != given.setup_deg || o.generator.soft_min_deg != given.soft_min_deg ||
           o.generator.soft_max_deg != given.soft_max_deg))
        throw std::invalid_argument(
            "--config " + a.config_path +
            ": its setup posture or soft limits differ from the dataset's session: resume "
            "continues that session; start a new dataset to change them");
    } else if (std::filesystem::exists(o.out)) {
      throw std::invalid_argument(o.out + ": exists (--resume continues it; remove it to start again)");
    }
    check(o.generator);
    check_command_limits(o.generator, controller);
    if (!a.only_trials_text.empty()) {
      if (a.stacks > 0) throw std::invalid_argument("--only-trials: --stacks deals the trials itself");
      o.only = parse_trial_list(a.only_trials_text, o.generator.trials);
    }
    if (a.stacks == 0 && (!a.stack_wrapper.empty() || !a.stack_cans.empty() || !a.logs_dir.empty()))
      throw std::invalid_argument("--stack-wrapper, --stack-can and --logs go with --stacks K");
  } catch (const std::invalid_argument& e) {
    fmt::print(err, "lancio: babble: {}\n", e.what());
    return host::ExitCode::usage;
  } catch (const config::ConfigError& e) {
    fmt::print(err, "lancio: babble: config {}\n", e.what());
    return host::ExitCode::refused;
  } catch (const dataset::DatasetError& e) {
    fmt::print(err, "lancio: babble: {}\n", e.what());
    return host::ExitCode::refused;
  }
  o.progress = a.quiet ? nullptr : &err;
  o.progress_tty = &err == &std::cerr && ::isatty(STDERR_FILENO) == 1;

  g_sigint.store(false);
  struct sigaction sa {
  }, old{};
  sa.sa_handler = babble_on_sigint;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;
  ::sigaction(SIGINT, &sa, &old);
  struct Restore {
    struct sigaction* old;
    ~Restore() { ::sigaction(SIGINT, old, nullptr); }
  } restore{&old};

  SessionResult r;
  try {
    if (a.stacks > 0) {
      StacksOptions so;
      so.session = o;
      so.stacks = a.stacks;
      so.command = stack_command(a, o);
      r = run_stacks(so, [] { return g_sigint.load(); });
    } else {
      r = run_session(o, endpoint, [] { return g_sigint.load(); });
    }
  } catch (const dataset::DatasetError& e) {
    fmt::print(err, "lancio: babble: {}\n", e.what());
    return host::ExitCode::refused;
  } catch (const std::invalid_argument& e) {
    fmt::print(err, "lancio: babble: {}\n", e.what());
    return host::ExitCode::usage;
  }
  const double speed = r.wall_s > 0 ? r.simulated_s / r.wall_s : 0.0;  // controller (simulated) s per wall s
  if (json) {
    nlohmann::json j;
    j["out"] = o.out;
    j["outcome"] = r.exit_code == host::ExitCode::ok            ? "done"
                   : r.exit_code == host::ExitCode::interrupted ? "interrupted"
                                                                : "stopped";
    j["message"] = r.message;
    j["trials_requested"] = o.generator.trials;
    j["stacks"] = r.stacks;
    j["trials_in_file"] = r.trials_in_file;
    j["kept"] = r.kept;
    j["discarded"] = r.discarded;
    j["discard_reasons"] = nlohmann::json::object();
    for (const auto& [k, v] : r.discard_reasons) j["discard_reasons"][k] = v;
    j["this_run"] = {{"kept", r.run_kept},
                     {"discarded", r.run_discarded},
                     {"truncated", r.run_truncated},
                     {"retried", r.retried},
                     {"wall_s", r.wall_s},
                     {"controller_s", r.simulated_s},
                     {"plan_steps_s", r.plan_s},
                     {"recorded_s", r.run_recorded_s},
                     {"kept_s", r.run_kept_s},
                     {"kept_share", r.run_recorded_s > 0 ? r.run_kept_s / r.run_recorded_s : 0.0},
                     {"controller_s_per_wall_s", speed}};
    out << j.dump(2) << '\n';
  } else {
    fmt::print(out, "{}: {} of {} trials: {} kept, {} discarded\n", o.out, r.trials_in_file,
               o.generator.trials, r.kept, r.discarded);
    for (const auto& [k, v] : r.discard_reasons) fmt::print(out, "  discarded: {}: {}\n", k, v);
    fmt::print(out,
               "this run: {} kept ({} of them truncated before an interruption), {} discarded, {} re-run; "
               "{:.1f} s of "
               "{:.1f} s measured kept ({:.1f} %); {:.1f} s wall, {:.1f} s of controller time ({:.1f} s of "
               "plan steps, "
               "the rest setup moves): {:.2f} controller s per wall s\n",
               r.run_kept, r.run_truncated, r.run_discarded, r.retried, r.run_kept_s, r.run_recorded_s,
               r.run_recorded_s > 0 ? 100.0 * r.run_kept_s / r.run_recorded_s : 0.0, r.wall_s, r.simulated_s,
               r.plan_s, speed);
    if (r.stacks > 0)
      fmt::print(out, "  on {} stack{} (controller time summed over them)\n", r.stacks,
                 r.stacks == 1 ? "" : "s");
  }
  if (r.exit_code == host::ExitCode::interrupted && r.stacks > 0)
    fmt::print(err, "lancio: babble: interrupted: the stacks were stopped; {}\n", r.message);
  else if (r.exit_code == host::ExitCode::interrupted)
    fmt::print(err, "lancio: babble: interrupted: the plan was aborted, {} trials kept in {}\n",
               r.trials_in_file, o.out);
  if (r.exit_code == host::ExitCode::refused) fmt::print(err, "lancio: babble: stopped: {}\n", r.message);
  return r.exit_code;
}

}  // namespace lancio::babble
