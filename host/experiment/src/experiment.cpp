// `lancio experiment reach|throw`: options, validation, the plan phase, the run phase, the outputs.
#include <signal.h>
#include <unistd.h>

#include <fmt/format.h>
#include <fmt/ostream.h>
#include <CLI/CLI.hpp>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <sstream>
#include <thread>

#include "internal.hpp"
#include "lancio/common/model.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/host/planner.hpp"
#include "lancio/host/throwing.hpp"

namespace lancio::experiment {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using detail::Interrupted;
using detail::StackError;
using detail::UsageError;

using host::ExitCode;

using detail::interrupted;
using detail::SigintScope;

double dist(const Vec3& a, const Vec3& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
std::string mm(const std::optional<double>& m) {
  return m ? fmt::format("{:.1f} mm", *m * 1000.0) : "–";
}
std::string clock_text(double s) {
  const long t = std::lround(std::max(0.0, s));
  return t >= 3600 ? fmt::format("{}:{:02}:{:02}", t / 3600, (t / 60) % 60, t % 60)
                   : fmt::format("{:02}:{:02}", t / 60, t % 60);
}
std::string num_text(double v) {
  return fmt::format("{}", v);
}

// A loaded model and what the runs need of it.
struct LoadedModel {
  ModelInfo info;
  std::vector<std::uint8_t> bytes;
  std::unique_ptr<model::Model> model;
  std::unique_ptr<planner::ForwardModel> forward;
  std::optional<throwing::Calibration> calibration;  // from the model's attachment
  std::optional<throwing::EnvelopeFile> envelope;    // from the model's attachment
  std::vector<throwing::ThrowFamily> families;       // from the model's attachment
  planner::Limits limits;  // the experiment's, with the release delay the model's calibration measured
};

// One run to do: which model, target, horizon; then its plan.
struct Spec {
  std::size_t model = 0;
  ReachTarget target;
  int steps = 0;
  std::size_t index = 0;  // in the experiment's full list (the throw's sim seed offset)
  std::string id;
  // filled by the plan phase
  std::vector<std::uint8_t> plan_bytes;
  Planned planned;
  std::optional<planner::ReachResult> reach;
  std::optional<planner::ThrowResult> thr;            // --planner knots
  std::optional<planner::PrimitiveThrowResult> prim;  // --planner primitive
  std::optional<throwing::Calibration> calibration;   // the one prim was planned with
};

std::string refused_of(const std::vector<std::string>& warnings) {
  // The planner's refusals overridden by force end with this (planner.cpp refuse_or_warn).
  static const std::string kForced = " (planned anyway: --force)";
  std::string r;
  for (const auto& w : warnings)
    if (w.size() >= kForced.size() && w.compare(w.size() - kForced.size(), kForced.size(), kForced) == 0)
      r += (r.empty() ? "" : "; ") + w.substr(0, w.size() - kForced.size());
  return r;
}

Planned planned_of(const planner::Solve& s, double beta, const std::string& file) {
  Planned p;
  p.plan_file = file;
  p.seconds = s.seconds;
  p.evaluations = s.evaluations;
  p.nlopt_result = s.nlopt_result;
  p.cost = s.cost;
  p.beta = beta;
  p.warnings = s.warnings;
  p.refused = refused_of(s.warnings);
  return p;
}

Vec3 last_row(const planner::RowMatrix& Y) {
  const auto k = Y.rows() - 1;
  return {Y(k, 0), Y(k, 1), Y(k, 2)};
}
std::vector<Vec3> rows_of(const planner::RowMatrix& Y) {
  std::vector<Vec3> v;
  for (Eigen::Index k = 0; k < Y.rows(); ++k) v.push_back({Y(k, 0), Y(k, 1), Y(k, 2)});
  return v;
}

class Experiment {
 public:
  Experiment(ExperimentArgs& a, const host::Endpoint& endpoint, bool json, std::ostream& out,
             std::ostream& err)
      : a_(a), endpoint_(endpoint), json_(json), out_(out), err_(err) {}

  ExitCode run() {
    is_reach_ = a_.task.empty() ? a_.reach_cmd && a_.reach_cmd->parsed() : a_.task == "reach";
    task_ = is_reach_ ? "reach" : "throw";
    primitive_ = !is_reach_ && a_.planner == "primitive";
    validate();      // throws UsageError / InputError / PlanRefused before anything starts
    load_results();  // results.json (--resume)
    make_specs();
    const std::size_t todo = specs_.size();
    say(fmt::format("{}: {} runs to do ({} in {})", task_, todo, done_before_, results_path()));
    if (todo > 0) {
      SigintScope sigint;
      detail::StackOptions so = detail::stack_options_of(a_, endpoint_, sub("logs"), err_);
      so.interrupted = interrupted;
      detail::Stack stack(so);
      stack.prepare();  // no controller, no binaries, no bus: said now, not after the plans
      make_dirs();
      try {
        if (!plan_all()) return finish(ExitCode::interrupted);
        const ExitCode rc = run_all(stack);
        stack.stop();  // lancio-rt, then lancio-sim, before the summary
        if (rc != ExitCode::ok) return finish(rc);
      } catch (...) {
        // The experiment stops (no controller, a file it cannot write, ...): the report of the finished runs
        // first.
        try {
          write_report();
        } catch (const std::exception&) {
        }
        throw;
      }
    }
    return finish(ExitCode::ok);
  }

 private:
  // ---- validation ----
  void validate() {
    if (a_.models.empty()) throw UsageError("--model: at least one model file");
    if (a_.out.empty()) throw UsageError("--out: the experiment's directory");
    try {
      algorithm_ = planner::parse_algorithm(a_.algorithm);
    } catch (const planner::PlanRefused& e) {
      throw UsageError(std::string("--algorithm: ") + e.what());
    }
    if (a_.knots == 1 || a_.knots < -1) throw UsageError("--knots: 0 (one variable per step) or at least 2");
    if (is_reach_) horizons_ = parse_horizons(a_.horizons);
    if (!is_reach_) {
      if (a_.planner != "primitive" && a_.planner != "knots")
        throw UsageError("--planner: primitive or knots, not " + a_.planner);
      if (a_.steps < 2 || a_.steps > 1000)
        throw UsageError(fmt::format("--steps: {} is outside 2..1000", a_.steps));
      if (!(a_.delay_s > 0) || !(a_.lead_s >= a_.delay_s))
        throw UsageError(
            fmt::format("--lead {} / --delay {}: need lead >= delay > 0 (s)", a_.lead_s, a_.delay_s));
      if (!a_.ball_offset.empty()) {
        try {
          ball_offset_ = host::parse_vector3(a_.ball_offset, "--ball-offset");
        } catch (const host::ImportError& e) {
          throw UsageError(e.what());
        }
      }
    }
    if (!a_.config.empty()) {
      limits_ = planner::limits_from_config(a_.config);  // PlanRefused names the file and key: exit 1
      a_.config = fs::absolute(a_.config).string();  // recorded, and given to lancio-rt, as an absolute path
    }
    if (a_.target_list)
      targets_ = *a_.target_list;
    else if (!a_.targets_file.empty())
      targets_ = read_targets_csv(a_.targets_file);
    else
      targets_ = is_reach_ ? thesis_targets() : default_throw_targets(limits_.setup_palm);
    // Models: every file read and parsed now, so a bad one stops the experiment before anything runs.
    std::map<std::string, int> per_kind;
    for (const auto& path : a_.models) {
      LoadedModel lm;
      try {
        planner::ModelFile mf = planner::read_model_file(path);
        lm.bytes = std::move(mf.bytes);
        lm.model = std::move(mf.model);
        lm.calibration = std::move(mf.calibration);
        lm.envelope = std::move(mf.envelope);
        lm.families = std::move(mf.families);
        std::string delay_from;
        lm.limits = planner::with_release_delay(limits_, mf.release_delay, &delay_from);
        if (!is_reach_) lm.info.release_delay = delay_from;  // what a reach plans with has no delay
      } catch (const planner::PlanRefused& e) {
        throw InputError(std::string("--model ") + e.what());
      }
      try {
        lm.forward = planner::ForwardModel::create(*lm.model, limits_.setup_palm);
      } catch (const std::invalid_argument& e) {
        throw InputError(fmt::format("--model {}: {}", path, e.what()));
      }
      lm.info.file = path;
      lm.info.kind = lm.model->kind == model::Kind::lstm ? "lstm" : "narx";
      lm.info.fingerprint = model::fingerprint(*lm.model);  // the attachment is not part of it
      for (const auto& other : models_)
        if (other.info.fingerprint == lm.info.fingerprint)
          throw UsageError(fmt::format("--model {}: the same model as {}", path, other.info.file));
      ++per_kind[lm.info.kind];
      models_.push_back(std::move(lm));
    }
    settings_ = {
        {"profile", a_.profile},
        {"seed", std::to_string(a_.seed)},
        {"algorithm", a_.algorithm},
        {"knots", a_.knots < 0 ? "default" : std::to_string(a_.knots)},
        {"beta", a_.beta < 0 ? "default" : num_text(a_.beta)},
        {"max_command_deg_s", a_.max_command_deg_s < 0 ? "default" : num_text(a_.max_command_deg_s)},
        {"max_palm_speed_m_s", a_.max_palm_speed_m_s < 0 ? "default" : num_text(a_.max_palm_speed_m_s)},
        {"max_evaluations", a_.max_evaluations < 0 ? "default" : std::to_string(a_.max_evaluations)},
        {"config", a_.config.empty() ? "default" : a_.config}};
    if (is_reach_) settings_["compensation"] = a_.compensation;
    if (!is_reach_ && a_.throw_compensation != "off") settings_["compensation"] = a_.throw_compensation;
    if (primitive_) {
      if (!a_.envelope.empty()) {
        try {
          envelope_ = throwing::read_envelope(a_.envelope);
        } catch (const std::invalid_argument& e) {
          throw InputError(std::string("--envelope ") + e.what());
        }
      }
      settings_["planner"] = "primitive";
      settings_["envelope"] = a_.envelope.empty() ? "the model's" : fs::absolute(a_.envelope).string();
      settings_["calibration"] = a_.no_calibration ? "off" : "the model's";
      settings_["lead_s"] = num_text(a_.lead_s);
    } else if (!is_reach_) {
      settings_["ball_offset"] = fmt::format("{},{},{}", ball_offset_[0], ball_offset_[1], ball_offset_[2]);
      settings_["lead_s"] = num_text(a_.lead_s);
      settings_["delay_s"] = num_text(a_.delay_s);
    }
  }

  // ---- OUT and results.json ----
  std::string results_path() const { return (fs::path(a_.out) / "results.json").string(); }
  std::string sub(const std::string& dir) const { return (fs::path(a_.out) / dir).string(); }

  void make_dirs() const {
    std::error_code ec;
    for (const char* d : {"", "plans", "runs", "plots", "logs"}) {
      fs::create_directories(fs::path(a_.out) / d, ec);
      if (ec)
        throw InputError(fmt::format("--out {}: cannot create {}: {}", a_.out,
                                     (fs::path(a_.out) / d).string(), ec.message()));
    }
  }

  void load_results() {
    if (fs::exists(a_.out) && !fs::is_directory(a_.out))
      throw UsageError("--out " + a_.out + ": not a directory");
    if (fs::exists(results_path())) results_ = read_results(results_path());
    const std::size_t have = is_reach_ ? results_.reach.size() : results_.throws.size();
    if (have > 0 && !a_.resume)
      throw UsageError(
          fmt::format("{} already holds {} {} runs: --resume continues them (same models and settings), "
                      "or give another --out",
                      results_path(), have, task_));
    if (have > 0) {
      const auto& old = is_reach_ ? results_.reach_settings : results_.throw_settings;
      if (is_reach_ && !old.count("compensation") && a_.compensation != "off")
        throw UsageError(
            fmt::format("--resume: the reach runs in {} were made before --compensation, open loop: "
                        "resume them with --compensation off, or give another --out",
                        results_path()));
      for (const auto& [k, v] : settings_) {
        const auto it = old.find(k);
        if (it != old.end() && it->second != v)
          throw UsageError(
              fmt::format("--resume: {} is {} here but {} in {}: resume continues that experiment; give "
                          "another --out to change it",
                          k, v, it->second, results_path()));
      }
    }
    // Model labels: a model already in the results keeps its label; a new one gets its kind, or kind2, kind3
    // ...
    for (auto& lm : models_) {
      const auto known =
          std::find_if(results_.models.begin(), results_.models.end(),
                       [&](const ModelInfo& m) { return m.fingerprint == lm.info.fingerprint; });
      if (known != results_.models.end()) {
        lm.info.label = known->label;
        known->file = lm.info.file;
        if (!lm.info.release_delay.empty()) known->release_delay = lm.info.release_delay;
        continue;
      }
      for (int n = 1;; ++n) {
        const std::string label = n == 1 ? lm.info.kind : fmt::format("{}{}", lm.info.kind, n);
        if (std::none_of(results_.models.begin(), results_.models.end(),
                         [&](const ModelInfo& m) { return m.label == label; })) {
          lm.info.label = label;
          break;
        }
      }
      results_.models.push_back(lm.info);
    }
    (is_reach_ ? results_.reach_settings : results_.throw_settings) = settings_;
  }

  // ---- the runs ----
  void make_specs() {
    std::size_t index = 0;
    const std::vector<int> horizons = is_reach_ ? horizons_ : std::vector<int>{a_.steps};
    for (std::size_t m = 0; m < models_.size(); ++m)
      for (const auto& t : targets_)
        for (const int h : horizons) {
          Spec s;
          s.model = m;
          s.target = t;
          s.steps = h;
          s.index = index++;
          // A primitive throw's length is the planner's: its id is the model and the target.
          s.id = primitive_ ? fmt::format("{}-{}", models_[m].info.label, t.name)
                            : fmt::format("{}-{}-{}", models_[m].info.label, t.name, h);
          if (primitive_) s.steps = 0;
          if (already_done(s)) {
            ++done_before_;
            continue;
          }
          specs_.push_back(std::move(s));
        }
    total_ = index;
  }

  bool already_done(const Spec& s) const {
    auto same = [&](const auto& run) {
      return run.id == s.id && run.model_fingerprint == models_[s.model].info.fingerprint &&
             (primitive_ || run.steps == s.steps) && run.target.xyz == s.target.xyz &&
             run.executed.outcome != "lost" && run.executed.outcome != "ended_early" &&
             run.executed.outcome != "not_run";
    };
    if (is_reach_) return std::any_of(results_.reach.begin(), results_.reach.end(), same);
    return std::any_of(results_.throws.begin(), results_.throws.end(), same);
  }

  template <typename Opt>
  void common_options(Opt& o, int steps) const {
    o.steps = steps;
    o.beta = a_.beta;
    o.algorithm = algorithm_;
    if (a_.knots >= 0) o.knots = a_.knots;
    o.max_command_deg_s = a_.max_command_deg_s;
    if (a_.max_palm_speed_m_s >= 0) o.max_palm_speed_m_s = a_.max_palm_speed_m_s;
    if (a_.max_evaluations > 0) o.max_evaluations = a_.max_evaluations;
    o.force = true;  // the experiment runs what the optimiser gives (the thesis did); the refusal is recorded
    o.limits = limits_;
  }

  // Plans every run first (see experiment.hpp: the lockstep stack would tick idle meanwhile). false:
  // interrupted.
  bool plan_all() {
    const auto t0 = Clock::now();
    for (std::size_t i = 0; i < specs_.size(); ++i) {
      if (interrupted()) return false;
      Spec& s = specs_[i];
      LoadedModel& lm = models_[s.model];
      const std::string base = (fs::path(sub("plans")) / s.id).string();
      std::unique_ptr<plan::Plan> p;
      std::string summary;
      double predicted = 0;
      if (is_reach_) {
        planner::ReachOptions o;
        common_options(o, s.steps);
        o.target = s.target.xyz;
        s.reach = planner::plan_reach(*lm.forward, o);
        p = planner::to_plan(*s.reach, lm.info.fingerprint);
        // A model's reach is corrected by default (plan::Correction::automatic); off marks it not to be.
        if (a_.compensation == "off") p->correction = plan::Correction::off;
        summary = planner::to_json(*s.reach);
        s.planned = planned_of(s.reach->solve, s.reach->beta, base + ".lncp");
        predicted = s.reach->predicted_error_m;
      } else if (primitive_) {
        const throwing::EnvelopeFile* env = envelope_ ? &*envelope_ : lm.envelope ? &*lm.envelope : nullptr;
        const throwing::Calibration* cal = !lm.calibration ? nullptr : &*lm.calibration;
        planner::ThrowGuessOptions g;
        g.seed = a_.seed;
        g.calibrate = !a_.no_calibration;
        std::string source;
        planner::PrimitiveThrowOptions o;
        const auto adjust = [&](planner::PrimitiveThrowOptions& to) {
          to.hand_open_lead_s = a_.lead_s;
          if (a_.max_evaluations > 0) to.max_evaluations = a_.max_evaluations;
          to.force = true;  // as the knot planner: run what it gives, record the refusal
        };
        s.prim = planner::plan_throw_from_families(*lm.forward, s.target.xyz, lm.limits, env, cal, g,
                                                   lm.families, adjust, &source, &o);
        // The calibration the plan used (the model's, or its family's), for the landing at the release.
        s.calibration = o.calibration != nullptr ? std::optional(*o.calibration) : std::nullopt;
        s.steps = static_cast<int>(s.prim->commands.rows());
        p = planner::to_plan(*s.prim, lm.info.fingerprint);
        if (a_.throw_compensation == "on") p->correction = plan::Correction::on;
        summary = planner::to_json(*s.prim);
        s.planned = planned_of(s.prim->solve, 0, base + ".lncp");
        s.planned.warnings.insert(s.planned.warnings.begin(), "guess: " + source);
        predicted = s.prim->expected_miss_m;
      } else {
        planner::ThrowOptions o;
        common_options(o, s.steps);
        o.target = s.target.xyz;
        o.ball_offset = ball_offset_;
        o.hand_open_lead_s = a_.lead_s;
        o.hand_open_delay_s = a_.delay_s;
        s.thr = planner::plan_throw(*lm.forward, o);
        p = planner::to_plan(*s.thr, lm.info.fingerprint);
        summary = planner::to_json(*s.thr);
        s.planned = planned_of(s.thr->solve, s.thr->beta, base + ".lncp");
        predicted = s.thr->predicted_miss_m;
      }
      s.plan_bytes = host::serialize_plan(*p);
      host::write_file(base + ".lncp", s.plan_bytes);
      const std::string side = summary + "\n";
      host::write_file(base + ".json", std::vector<std::uint8_t>(side.begin(), side.end()));
      const double per = since(t0) / static_cast<double>(i + 1);
      say(fmt::format("plan {}/{} {} {} {} steps: {} {:.1f} mm, {:.1f} s, {} evaluations ({}){}; ETA {}",
                      i + 1, specs_.size(), lm.info.label, s.target.name, s.steps,
                      is_reach_ ? "predicted error" : "predicted miss", predicted * 1000.0, s.planned.seconds,
                      s.planned.evaluations, s.planned.nlopt_result,
                      s.planned.refused.empty() ? "" : "; refused without force",
                      clock_text(per * static_cast<double>(specs_.size() - i - 1))));
    }
    return true;
  }

  // Runs every planned run; returns the exit code.
  ExitCode run_all(detail::Stack& stack) {
    std::unique_ptr<detail::Runner> runner;
    bool warned_no_can = false;
    const auto t0 = Clock::now();
    std::size_t ran = 0;
    try {
      for (std::size_t i = 0; i < specs_.size(); ++i) {
        if (interrupted()) return ExitCode::interrupted;
        Spec& s = specs_[i];
        const std::uint64_t seed = a_.seed;
        // One stack for every run: after a throw lancio-rt closes the hand in its setup move and lancio-sim
        // puts the ball back into it (a landed ball, fingers closed), so the next throw starts with the ball
        // held.
        if (!stack.is_open()) {
          stack.open(seed);
          runner.reset();
        }
        (is_reach_ ? results_.reach_stack : results_.throw_stack) = stack.describe();
        if (!runner) runner = std::make_unique<detail::Runner>(stack.endpoint());

        const std::string run_dir = (fs::path(sub("runs")) / s.id).string();
        fs::create_directories(run_dir);
        const std::string can_log = (fs::path(run_dir) / "can.log").string();
        std::unique_ptr<detail::CanRecorder> recorder;
        try {
          recorder = std::make_unique<detail::CanRecorder>(stack.can(), can_log);
        } catch (const StackError& e) {
          if (stack.own()) throw;
          if (!warned_no_can)
            say(fmt::format(
                "cannot listen on {} ({}): measuring lancio-rt's palm instead of TRUTH, no BALL, no "
                "hand-open timing",
                stack.can(), e.what()));
          warned_no_can = true;
        }

        detail::PlanToRun p;
        p.plan_bytes = s.plan_bytes;
        p.model_bytes = &models_[s.model].bytes;
        p.steps = s.steps;
        p.is_throw = !is_reach_;
        detail::RunOutcome o;
        std::string not_run;
        if (!is_reach_ && !stack.own()) {
          // A robot's ball is put back by hand: refuse to throw without it.
          const auto st = runner->status();
          if (st.ball_known && st.ball_state != static_cast<std::uint8_t>(can::BallState::held))
            not_run = "the ball is not in the hand: put it back, then --resume";
        }
        if (not_run.empty()) {
          try {
            o = runner->run(p, recorder.get(), interrupted);
          } catch (const host::ConnectError& e) {
            if (!stack.own()) throw;
            o.executed.outcome = "lost";
            o.executed.message = lost_message(stack, e.what());
          } catch (const host::ProtocolError& e) {
            if (!stack.own()) throw;
            o.executed.outcome = "lost";
            o.executed.message = lost_message(stack, e.what());
          } catch (const StackError& e) {
            // Our lancio-rt stuck (not ticking, a fault that comes back after reset, e.g. the arm held
            // outside the safety zone): a fresh stack starts again from the setup posture.
            if (!stack.own()) throw;
            o.executed.outcome = "lost";
            o.executed.message = e.what();
          }
        } else {
          o.executed.message = not_run;
        }
        if (recorder) {
          recorder->stop();
          o.executed.can_frames = recorder->frames();
          o.executed.can_dropped = recorder->dropped();
          o.executed.can_log = can_log;
          if (!recorder->error().empty()) say(fmt::format("{}: CAN recorder: {}", s.id, recorder->error()));
        }
        if (o.interrupted) return ExitCode::interrupted;  // the partial run is not recorded
        o.executed.sim_seed = stack.own() ? seed : 0;
        ++ran;
        record(s, o);
        const double per = since(t0) / static_cast<double>(ran);
        progress_line(i, s, per * static_cast<double>(specs_.size() - i - 1));
        if (o.executed.outcome == "lost") {
          // Our stack died or stopped answering: start it again for the next run (a throw restarts anyway).
          runner.reset();
          stack.stop();
        }
      }
    } catch (const Interrupted&) {
      return ExitCode::interrupted;
    }
    return ExitCode::ok;
  }

  // The connection's error, and which of our children died and how (it may take a moment to become a zombie).
  std::string lost_message(detail::Stack& stack, const std::string& what) {
    for (int i = 0; i < 20; ++i) {
      try {
        stack.check_alive();
      } catch (const StackError& e) {
        return fmt::format("{} ({})", what, e.what());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return what;
  }

  // ---- measuring a run and recording it ----
  void record(const Spec& s, const detail::RunOutcome& o) {
    const LoadedModel& lm = models_[s.model];
    std::optional<RunLog> log;
    std::string log_error;
    if (!o.executed.can_log.empty()) {
      try {
        log = RunLog::read(o.executed.can_log);
      } catch (const InputError& e) {
        log_error = e.what();
      }
    }
    const std::string plots = sub("plots");
    const std::string who =
        lm.info.label == lm.info.kind ? lm.info.label : fmt::format("{} ({})", lm.info.label, lm.info.kind);
    const std::string title =
        fmt::format("{} {}, target {}, {} steps", is_reach_ ? "reach" : "throw", who, s.target.name, s.steps);
    if (is_reach_) {
      ReachRun r;
      r.id = s.id;
      r.model = lm.info.label;
      r.model_fingerprint = lm.info.fingerprint;
      r.target = s.target;
      r.steps = s.steps;
      r.planned = s.planned;
      r.predicted_error_m = s.reach->predicted_error_m;
      r.predicted_final = last_row(s.reach->predicted);
      r.executed = o.executed;
      if (!log_error.empty()) r.executed.message += (r.executed.message.empty() ? "" : "; ") + log_error;
      r.trajectory.predicted = rows_of(s.reach->predicted);
      const bool ended = o.executed.outcome == "done";
      std::optional<Vec3> reached, settled;
      if (log && log->has_ticks()) {
        const ReachMeasurement m = measure_reach(*log, o.step_ticks, kReachSettleTicks);
        r.trajectory.actual = m.actual;
        if (m.reached) {
          r.source = "truth";
          reached = m.reached;
          settled = m.settled;
        }
      }
      if (r.source.empty() && !o.measured.empty()) {
        // No ground truth (a robot): lancio-rt's measured palm at the start of tick t + 1 = the end of tick
        // t.
        const auto ticks = detail::complete_ticks(o.step_ticks);
        auto measured_after = [&](std::uint64_t t) -> std::optional<Vec3> {
          const auto it = o.measured.find(t + 1);
          if (it == o.measured.end()) return std::nullopt;
          return it->second;
        };
        if (!ticks.empty()) {
          r.trajectory.actual.clear();
          for (const auto t : ticks) r.trajectory.actual.push_back(measured_after(t));
          for (int k = 1; k <= kReachSettleTicks; ++k)
            r.trajectory.actual.push_back(measured_after(ticks.back() + static_cast<std::uint64_t>(k)));
          reached = measured_after(ticks.back());
          settled = measured_after(ticks.back() + kReachSettleTicks);
          if (reached) r.source = "measured";
        }
      }
      if (ended && reached) {
        r.reached = reached;
        r.error_m = dist(*reached, s.target.xyz);
        r.error_yz_m = std::hypot((*reached)[1] - s.target.xyz[1], (*reached)[2] - s.target.xyz[2]);
        r.success = *r.error_m <= kToleranceM;
        if (settled) r.settled = settled, r.settled_error_m = dist(*settled, s.target.xyz);
      } else if (!ended) {
        r.source.clear();  // a plan that did not end reached nothing
      }
      plot(plots, r.id, title, r.trajectory);
      replace(results_.reach, std::move(r));
    } else {
      ThrowRun r;
      r.id = s.id;
      r.model = lm.info.label;
      r.model_fingerprint = lm.info.fingerprint;
      r.target = s.target;
      r.steps = s.steps;
      r.planned = s.planned;
      const planner::RowMatrix* predicted = nullptr;
      if (s.prim) {
        const auto& t = *s.prim;
        r.planner = "primitive";
        r.hand_open_step = t.primitive.hand_open_step;
        r.leave_step = t.release_step;
        r.release_step = t.release_step;
        r.release_point = t.release_point;
        r.release_velocity = t.release_velocity;
        r.predicted_landing = t.predicted_landing;
        r.predicted_miss_m = t.nominal_miss_m;
        r.expected_miss_m = t.expected_miss_m;
        r.landing_spread_m = t.landing_spread_m;
        r.calibrated = t.calibrated;
        r.path_residual_throws = t.path_residual_throws;
        if (t.family >= 0) r.family = t.family + 1;
        r.envelope_distance_m = t.envelope_distance_m;
        r.flight_time_s = t.flight_time_s;
        r.lead_s = t.hand_open_lead_s;
        predicted = &t.predicted;
      } else {
        const auto& t = *s.thr;
        r.leave_step = t.leave_step;
        r.release_step = t.release_step;
        r.release_point = t.release_point;
        r.release_velocity = t.release_velocity;
        r.predicted_landing = t.predicted_landing;
        r.predicted_miss_m = t.predicted_miss_m;
        r.expected_miss_m = t.predicted_miss_m;
        r.flight_time_s = t.flight_time_s;
        r.lead_s = t.hand_open_lead_s;
        predicted = &t.predicted;
      }
      r.executed = o.executed;
      if (!log_error.empty()) r.executed.message += (r.executed.message.empty() ? "" : "; ") + log_error;
      r.trajectory.predicted = rows_of(*predicted);
      if (log && log->has_ticks()) {
        const ThrowMeasurement m = measure_throw(*log, o.step_ticks, r.release_step, kThrowWaitTicks);
        r.hand_open_tick = m.hand_open_tick;
        r.hand_open_frames = m.hand_open_frames;
        r.release_step_tick = m.release_step_tick;
        r.flying_tick = m.flying_tick;
        r.landed_tick = m.landed_tick;
        if (m.hand_open_tick && m.release_step_tick)
          r.lead_ticks = static_cast<int>(static_cast<std::int64_t>(*m.release_step_tick) -
                                          static_cast<std::int64_t>(*m.hand_open_tick));
        if (m.hand_open_tick && m.flying_tick)
          r.delay_ticks = static_cast<int>(static_cast<std::int64_t>(*m.flying_tick) + 1 -
                                           static_cast<std::int64_t>(*m.hand_open_tick));
        r.ball_release_point = m.ball_release_point;
        r.landing = m.landing;
        if (m.landing) {
          r.source = "ball";
          r.landing_error_m = dist(*m.landing, s.target.xyz);
        }
        r.trajectory.actual = m.actual;
        r.ball_path = m.ball_path;
        r.release_time_s = m.release_time_s;
        r.release_delay_s = m.release_delay_s;
        r.ball_release_velocity = m.ball_release_velocity;
        r.palm_release_velocity = m.palm_release_velocity;
        if (m.release_time_s && m.palm_release_point && m.ball_release_velocity) {
          const double plane = s.target.xyz[1];
          const throwing::Landing b = throwing::land(*m.palm_release_point, *m.ball_release_velocity, plane);
          r.ballistic_landing = b.point;
          // The model's palm at the instant the ball actually left, and where that would have thrown it.
          const throwing::PalmAt at =
              throwing::palm_at(*predicted, limits_.setup_palm, *m.release_time_s, kTickS);
          r.model_release_point = at.p;
          r.model_release_velocity = at.v;
          Vec3 l = throwing::land(at.p, at.v, plane).point;
          r.model_landing = l;
          if (s.prim && s.prim->calibrated && s.calibration) {
            const throwing::Vec2 c = s.calibration->local(s.target.xyz).correction(at.p, at.v);
            l[0] += c[0], l[2] += c[1];
          }
          r.planned_landing_at_release = l;
          if (m.palm_release_velocity) r.release_velocity_error_m_s = dist(at.v, *m.palm_release_velocity);
          if (m.landing) r.model_error_m = std::hypot((*m.landing)[0] - l[0], (*m.landing)[2] - l[2]);
          r.timing_error_m = std::hypot(l[0] - r.predicted_landing[0], l[2] - r.predicted_landing[2]);
        }
        if (m.release_time_s && m.release_delay_s) {
          if (const auto a = arm_timing(m.actual, limits_.setup_palm, *m.release_time_s - *m.release_delay_s,
                                        models_[s.model].limits.release_delay, s.target.xyz)) {
            r.arm_landing_spread_m = a->landing_spread_m;
            r.arm_within_5cm_share = a->within_share;
          }
        }
      }
      plot(plots, r.id, title, r.trajectory);
      throw_views(plots, r, title);
      replace(results_.throws, std::move(r));
    }
    write_file_atomic(results_path(), to_json(results_));
  }

  void plot(const std::string& dir, const std::string& id, const std::string& title, const Trajectory& tr) {
    try {
      write_run_plots(dir, id, title, tr);
    } catch (const std::exception& e) {
      say(fmt::format("{}: {}", id, e.what()));  // a plot is not worth stopping the experiment for
    }
  }

  void throw_views(const std::string& dir, const ThrowRun& r, const std::string& title) {
    try {
      write_throw_views(dir, r, limits_.setup_palm, title);
    } catch (const std::exception& e) {
      say(fmt::format("{}: {}", r.id, e.what()));
    }
  }

  template <typename Run>
  static void replace(std::vector<Run>& runs, Run r) {
    for (auto& x : runs)
      if (x.id == r.id) {
        x = std::move(r);
        return;
      }
    runs.push_back(std::move(r));
  }

  void progress_line(std::size_t i, const Spec& s, double eta_s) {
    const std::string head = fmt::format("run {}/{} {} {} {} steps", done_before_ + i + 1, total_,
                                         models_[s.model].info.label, s.target.name, s.steps);
    std::string body;
    if (is_reach_) {
      const ReachRun& r = *std::find_if(results_.reach.begin(), results_.reach.end(),
                                        [&](const ReachRun& x) { return x.id == s.id; });
      body = fmt::format("planned {:.1f} mm, measured {}{}", r.predicted_error_m * 1000.0, mm(r.error_m),
                         r.error_m ? fmt::format(" ({}) {}", r.source, r.success ? "✓" : "×") : "");
      if (r.executed.outcome != "done")
        body +=
            fmt::format(", {}{}", r.executed.outcome, r.executed.fault.empty() ? "" : " " + r.executed.fault);
      body += fmt::format(", {:.1f} s", r.executed.wall_s);
    } else {
      const ThrowRun& r = *std::find_if(results_.throws.begin(), results_.throws.end(),
                                        [&](const ThrowRun& x) { return x.id == s.id; });
      body = fmt::format(
          "{} miss {:.1f} mm, landing error {} (model {}, timing {}), hand-open lead {} ticks, release delay "
          "{}",
          r.planner == "primitive" ? "expected" : "predicted",
          (r.planner == "primitive" ? r.expected_miss_m : r.predicted_miss_m) * 1000.0, mm(r.landing_error_m),
          mm(r.model_error_m), mm(r.timing_error_m), r.lead_ticks ? std::to_string(*r.lead_ticks) : "–",
          r.release_delay_s ? fmt::format("{:.3f} s", *r.release_delay_s) : "–");
      if (r.executed.outcome != "done")
        body +=
            fmt::format(", {}{}", r.executed.outcome, r.executed.fault.empty() ? "" : " " + r.executed.fault);
      body += fmt::format(", {:.1f} s", r.executed.wall_s);
    }
    say(fmt::format("{}: {}; ETA {}", head, body, clock_text(eta_s)));
  }

  std::string write_report() {
    const std::string report = (fs::path(a_.out) / "report.md").string();
    write_file_atomic(report, render_report(results_, "plots"));
    return report;
  }

  ExitCode finish(ExitCode rc) {
    // The report from whatever results.json holds (also after an interruption: every finished run is in it).
    const std::string report = write_report();
    if (!fs::exists(results_path())) write_file_atomic(results_path(), to_json(results_));
    if (json_)
      out_ << summary_json(results_, task_);
    else
      out_ << fmt::format("{} experiment: {}, report {}\n", task_, results_path(), report)
           << summary_text(results_, task_);
    if (rc == ExitCode::interrupted)
      fmt::print(err_,
                 "lancio: experiment: interrupted: the running plan was aborted; {} keeps every finished run "
                 "(--resume continues)\n",
                 results_path());
    return rc;
  }

  void say(const std::string& line) {
    if (!a_.quiet) fmt::print(err_, "experiment: {}\n", line);
  }

  ExperimentArgs& a_;
  const host::Endpoint& endpoint_;
  bool json_;
  std::ostream& out_;
  std::ostream& err_;
  bool is_reach_ = true;
  std::string task_;
  planner::Algorithm algorithm_ = planner::Algorithm::lbfgs;
  std::vector<int> horizons_;
  Vec3 ball_offset_{};
  bool primitive_ = false;
  std::optional<throwing::EnvelopeFile> envelope_;  // --envelope
  planner::Limits limits_;
  std::vector<ReachTarget> targets_;
  std::vector<LoadedModel> models_;
  std::map<std::string, std::string> settings_;
  Results results_;
  std::vector<Spec> specs_;
  std::size_t done_before_ = 0, total_ = 0;
};

void add_common(CLI::App* c, ExperimentArgs& a) {
  c->add_option("--model", a.models, "model file (LNCM); repeat for several models: each runs every target")
      ->required();
  c->add_option("--out", a.out,
                "the experiment's directory (created): results.json, report.md, plans/, runs/, plots/, logs/")
      ->required();
  c->add_option("--profile", a.profile,
                "lancio-sim's profile when the experiment starts it: ideal | icub (default ideal)")
      ->check(CLI::IsMember({"ideal", "icub"}));
  c->add_option("--seed", a.seed, "lancio-sim's seed (a throw uses seed + the run's index; default 1)");
  c->add_option(
      "--algorithm", a.algorithm,
      "NLopt algorithm: slsqp | ccsaq | mma | lbfgs (default lbfgs, chosen by `lancio plan bench`)");
  c->add_option(
      "--knots", a.knots,
      "command knots per joint (0: one per step, the thesis's formulation; default: the planner's)");
  c->add_option("--beta", a.beta, "smoothness weight (default: NARX 0.005, LSTM 0.001)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--max-command-deg-s", a.max_command_deg_s, "also bound |command| by this (deg/s)")
      ->check(CLI::PositiveNumber);
  c->add_option("--max-palm-speed", a.max_palm_speed_m_s,
                "keep the predicted palm slower than this, m/s (0: off; default: the planner's)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--max-evaluations", a.max_evaluations,
                "optimiser evaluations per plan (default: the planner's)")
      ->check(CLI::PositiveNumber);
  c->add_option("--config", a.config,
                "lancio-rt's TOML configuration: limits for the planner, and lancio-rt's --config "
                "when the experiment starts it");
  c->add_option("--sim", a.sim_path,
                "lancio-sim binary (default: beside lancio, in its build tree, or on $PATH)");
  c->add_option("--rt", a.rt_path,
                "lancio-rt binary (default: beside lancio, in its build tree, or on $PATH)");
  c->add_option("--can", a.can,
                "CAN interface of the experiment's own stack, and the one listened to (default $LANCIO_CAN, "
                "else vcan0)")
      ->envname("LANCIO_CAN")
      ->default_val("vcan0");
  c->add_flag("--resume", a.resume,
              "skip the runs results.json already holds for the same model (same settings)");
  c->add_flag("--quiet", a.quiet, "no progress on stderr");
}

}  // namespace

CLI::App* add_experiment(host::Commands& commands, ExperimentArgs& a) {
  auto* e =
      commands.group(commands.root(), "experiment",
                     "reach / throw experiments on lancio-rt (started with lancio-sim when none answers): "
                     "plan, run, measure from the CAN log, results.json, report.md, plots");
  const host::Commands::Run run = [&a](const host::Context& c) {
    return run_experiment(a, c.endpoint(), c.json, c.out, c.err);
  };
  a.reach_cmd = commands.add(
      *e, "reach",
      "reach each target at each horizon with each model (the thesis's Tables 4.2-4.13); success at 9 mm",
      run);
  add_common(a.reach_cmd, a);
  a.reach_cmd->add_option("--targets", a.targets_file,
                          "CSV name,x,y,z (m) (default: the thesis's Table 4.1, ten targets)");
  a.reach_cmd->add_option("--horizons", a.horizons, "horizons in steps of 10 ms (default 50,100,200)");
  a.reach_cmd
      ->add_option(
          "--compensation", a.compensation,
          "on: lancio-rt corrects the reach online (its default for a model's reach); off: the plans "
          "say not to, open loop as the thesis (default on)")
      ->check(CLI::IsMember({"on", "off"}));
  a.throw_cmd = commands.add(
      *e, "throw", "throw the ball at targets outside the workspace; landing from BALL frames", run);
  add_common(a.throw_cmd, a);
  a.throw_cmd->add_option(
      "--targets", a.targets_file,
      "CSV name,x,y,z (m) (default: five floor targets, Y = 0, 0.2-0.5 m forward of the setup palm)");
  a.throw_cmd
      ->add_option(
          "--compensation", a.throw_compensation,
          "on: lancio-rt corrects the throw online through its burst, from the tracker's palm against "
          "the plan's predicted palm; off: open loop (default off)")
      ->check(CLI::IsMember({"on", "off"}));
  a.throw_cmd->add_option("--steps", a.steps, "plan steps of the knot planner (default 100)")
      ->check(CLI::Range(2, 1000));
  a.throw_cmd
      ->add_option(
          "--planner", a.planner,
          "primitive (default: a throw primitive robust to the release delay, with the model's landing "
          "calibration) | knots (the thesis's formulation)")
      ->check(CLI::IsMember({"primitive", "knots"}));
  a.throw_cmd->add_option(
      "--envelope", a.envelope,
      "the throwing envelope (lancio throw envelope's envelope.json; default: the one stored in "
      "the model by lancio throw calibrate, if any): the guess, and a check of each target");
  a.throw_cmd->add_flag("--no-calibration", a.no_calibration,
                        "plan without the landing calibration stored in the model");
  a.throw_cmd->add_option("--ball-offset", a.ball_offset,
                          "X,Y,Z ball centre - palm centre while held, m (default 0,0,0)");
  a.throw_cmd
      ->add_option(
          "--lead", a.lead_s,
          fmt::format("hand-open lead before the release step, s (default {})", robot::kHandOpenLeadS))
      ->check(CLI::PositiveNumber);
  a.throw_cmd
      ->add_option("--delay", a.delay_s,
                   fmt::format("the hand's expected command-to-release time, s (default {})",
                               robot::kReleaseDelayMeanS))
      ->check(CLI::PositiveNumber);
  return e;
}

namespace {
// The exit status of an error that ended an experiment (the codes of experiment.hpp).
ExitCode exit_code_of(const std::exception& e) {
  if (dynamic_cast<const UsageError*>(&e) || dynamic_cast<const std::invalid_argument*>(&e))
    return ExitCode::usage;  // parse_horizons and friends throw invalid_argument
  if (dynamic_cast<const StackError*>(&e) || dynamic_cast<const host::ConnectError*>(&e) ||
      dynamic_cast<const host::ProtocolError*>(&e))
    return ExitCode::cannot_connect;
  return ExitCode::refused;  // InputError, planner::PlanRefused, anything else
}
}  // namespace

ExitCode run_experiment(ExperimentArgs& a, const host::Endpoint& endpoint, bool json, std::ostream& out,
                        std::ostream& err) {
  try {
    Experiment x(a, endpoint, json, out, err);
    return x.run();
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: experiment: {}\n", e.what());
    return exit_code_of(e);
  }
}

}  // namespace lancio::experiment
