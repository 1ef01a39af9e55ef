#include "lancio/host/cli.hpp"
#include "lancio/host/babble.hpp"
#include "lancio/host/experiment.hpp"
#include "lancio/host/learning_cli.hpp"
#include "lancio/host/lstm_cli.hpp"
#include "lancio/host/planner.hpp"
#include "lancio/host/select.hpp"

#include <fmt/core.h>
#include <fmt/ostream.h>
#include <CLI/CLI.hpp>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>
#include <thread>

#include "lancio/host/client.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/launch/launch.hpp"

namespace lancio::host {

namespace {

using nlohmann::json;

std::atomic<bool> g_interrupted{false};
extern "C" void on_sigint(int) {
  g_interrupted.store(true);
}

constexpr double kSuccessToleranceM = 0.009;  // a reach succeeds within 9 mm (docs/design.md "Reaching")

// A bad option or combination of options (exit usage).
struct UsageError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

struct Globals {
  std::string socket = "/run/lancio/lancio-rt.sock";
  std::string tcp;
  std::string key_path;
  std::string state_dir;
  double timeout_s = 5.0;
  bool json = false;
};

Endpoint endpoint_of(const Globals& g) {
  Endpoint e;
  e.unix_path = g.socket;
  e.tcp = g.tcp;
  if (!g.key_path.empty()) e.key = load_key_file(g.key_path);
  if (!g.tcp.empty() && !e.key) throw UsageError("--tcp needs --key (every TCP message is signed)");
  e.state_dir = g.state_dir;
  e.timeout = std::chrono::milliseconds(static_cast<long>(g.timeout_s * 1000));
  return e;
}

json vec3_or_null(bool valid, const std::array<double, 3>& v) {
  if (!valid) return nullptr;
  return json::array({v[0], v[1], v[2]});
}

json status_json(const command::StatusInfo& s) {
  json j;
  j["state"] = std::string(command::text_of(s.state_name));
  j["phase"] = std::string(command::text_of(s.phase_name));
  j["fault"] = s.fault ? json(std::string(command::text_of(s.fault_name))) : json(nullptr);
  j["fault_code"] = s.fault;
  j["fault_reason"] = std::string(command::text_of(s.fault_reason));
  j["tick"] = s.tick;
  j["has_plan"] = s.has_plan;
  j["plan_step"] = s.plan_step;
  j["plan_steps"] = s.plan_steps;
  j["plan_fingerprint"] = s.plan_fingerprint ? json(hex64(s.plan_fingerprint)) : json(nullptr);
  j["model_fingerprint"] = s.model_fingerprint ? json(hex64(s.model_fingerprint)) : json(nullptr);
  j["overruns"] = s.overruns;
  j["telemetry_drops"] = s.telemetry_drops;
  j["can_log_drops"] = s.can_log_drops;
  j["measured_palm"] = vec3_or_null(s.palm_valid, s.measured_palm);
  j["predicted_palm"] = vec3_or_null(s.predicted_valid, s.predicted_palm);
  static const char* ball_states[] = {"held", "flying", "landed"};
  j["ball"] = s.ball_known ? json{{"state", s.ball_state < 3 ? ball_states[s.ball_state] : "unknown"},
                                  {"position", vec3_or_null(true, s.ball)}}
                           : json(nullptr);
  return j;
}

json answer_json(const Answer& a) {
  return json{{"request", std::string(command::to_string(a.request))},
              {"accepted", a.accepted()},
              {"code", std::string(command::to_string(a.code))},
              {"reason", a.reason},
              {"status", status_json(a.status)}};
}

json counters_json(const std::optional<command::Counters>& k) {
  if (!k) return nullptr;
  return json{{"implausible_joint", k->implausible_joint},   {"implausible_palm", k->implausible_palm},
              {"unconfirmed_status", k->unconfirmed_status}, {"foreign_frames", k->foreign_frames},
              {"resent_commands", k->resent_commands},       {"clients_dropped", k->clients_dropped},
              {"clients_evicted", k->clients_evicted},       {"clients_refused", k->clients_refused}};
}

void print_counters_text(std::ostream& out, const command::Counters& k) {
  fmt::print(
      out, "dropped readings: {} joint, {} palm, {} status; foreign master frames: {}; resent commands: {}\n",
      k.implausible_joint, k.implausible_palm, k.unconfirmed_status, k.foreign_frames, k.resent_commands);
  fmt::print(out, "server: {} silent or idle clients closed, {} displaced, {} refused\n", k.clients_dropped,
             k.clients_evicted, k.clients_refused);
}

std::string vec_text(const std::array<double, 3>& v) {
  return fmt::format("({:.4f}, {:.4f}, {:.4f}) m", v[0], v[1], v[2]);
}

void print_status_text(std::ostream& out, const command::StatusInfo& s) {
  fmt::print(out, "state: {} ({})", command::text_of(s.state_name), command::text_of(s.phase_name));
  if (s.fault)
    fmt::print(out, "  fault: {}: {}", command::text_of(s.fault_name), command::text_of(s.fault_reason));
  fmt::print(out, "\n");
  if (s.has_plan) {
    fmt::print(out, "plan: {:016x}, {} steps", s.plan_fingerprint, s.plan_steps);
    if (s.plan_step >= 0) fmt::print(out, ", at step {}", s.plan_step);
    fmt::print(out, "\n");
  } else {
    fmt::print(out, "plan: none\n");
  }
  if (s.palm_valid) fmt::print(out, "palm: {}\n", vec_text(s.measured_palm));
  fmt::print(out, "tick: {}, overruns: {}, telemetry drops: {}\n", s.tick, s.overruns, s.telemetry_drops);
}

// Prints one answer; returns the exit code for it.
ExitCode report(const Globals& g, std::ostream& out, std::ostream& err, const Answer& a) {
  if (g.json) {
    out << answer_json(a).dump(2) << "\n";
  } else if (a.accepted()) {
    fmt::print(out, "{}: accepted\n", command::to_string(a.request));
    print_status_text(out, a.status);
  } else {
    fmt::print(err, "{}: refused ({}): {}\n", command::to_string(a.request), command::to_string(a.code),
               a.reason);
  }
  return a.accepted() ? ExitCode::ok : ExitCode::refused;
}

// `lancio status`: the state and the counters. A controller that does not know the counters request yet (it
// closes the connection) is asked for the state alone, and the counters are reported as unknown. With
// wait_ready_s > 0 it first waits, as `lancio stack` does, until lancio-rt answers and is up
// (host::probe_up): cannot_connect when it is not within that time; a fault on the way is reported and the
// status printed, refused.
ExitCode cmd_status(const Globals& g, double wait_ready_s, std::ostream& out, std::ostream& err) {
  const Endpoint endpoint = endpoint_of(g);
  bool faulted = false;
  if (wait_ready_s > 0) {
    try {
      launch::wait_until(
          "lancio-rt at " + (endpoint.tcp.empty() ? endpoint.unix_path : "tcp " + endpoint.tcp) + " is up",
          [&](std::string& note) { return probe_up(endpoint, note); }, {},
          std::chrono::milliseconds(static_cast<long>(wait_ready_s * 1000)), std::chrono::milliseconds(100));
    } catch (const StartupFault& e) {
      fmt::print(err, "status: {}\n", e.what());
      faulted = true;
    } catch (const launch::Error& e) {
      fmt::print(err, "status: {}\n", e.what());
      return ExitCode::cannot_connect;
    }
  }
  std::optional<command::Counters> counters;
  std::optional<Answer> answer;
  try {
    Connection c(endpoint);
    command::Counters k;
    answer = c.counters(k);
    if (answer->accepted()) counters = k;
  } catch (const ProtocolError&) {
  } catch (const ConnectError&) {
  }
  if (!answer || answer->code == command::ResultCode::malformed) {
    Connection c(endpoint);
    answer = c.request(command::Type::status);
  }
  answer->request = command::Type::status;
  if (g.json) {
    json j = answer_json(*answer);
    j["counters"] = counters_json(counters);
    out << j.dump(2) << "\n";
    return answer->accepted() && !faulted ? ExitCode::ok : ExitCode::refused;
  }
  const ExitCode rc = report(g, out, err, *answer);
  if (answer->accepted() && counters) print_counters_text(out, *counters);
  return faulted ? ExitCode::refused : rc;
}

struct ModelArgs {
  std::string model_path;
  std::string model_ref;
  bool no_model = false;  // run a plan that names a model without it (no in-loop prediction), on purpose
};

// Reads the plan and model files for an upload. Throws.
struct UploadInput {
  std::vector<std::uint8_t> plan_bytes, model_bytes;
  std::unique_ptr<plan::Plan> plan = std::make_unique<plan::Plan>();
  command::ModelSource source = command::ModelSource::none;
  std::uint64_t reference = 0;
};
UploadInput read_upload(const std::string& plan_path, const ModelArgs& m, std::ostream& err) {
  UploadInput in;
  in.plan_bytes = read_file(plan_path);
  plan::PlanError e;
  if (!plan::parse(in.plan_bytes, *in.plan, e)) {
    std::string field(e.field);
    if (e.index >= 0) field += "[" + std::to_string(e.index) + "]";
    if (e.joint >= 0) field += "[" + std::to_string(e.joint) + "]";
    throw std::runtime_error(plan_path + ": not a valid plan: " + field + ": " + std::string(e.reason));
  }
  if (!m.model_path.empty()) {
    in.model_bytes = read_file(m.model_path);
    in.source = command::ModelSource::inline_bytes;
  } else if (!m.model_ref.empty()) {
    in.source = command::ModelSource::reference;
    in.reference =
        m.model_ref == "plan" ? in.plan->model_fingerprint : std::strtoull(m.model_ref.c_str(), nullptr, 16);
    if (in.reference == 0)
      throw UsageError("--model-ref: a 16-hex-digit fingerprint, or 'plan' (the plan's model)");
  } else if (in.plan->model_fingerprint != 0) {
    // Without its model lancio-rt runs the plan with no in-loop prediction: no model safety-zone or deviation
    // check. Only on purpose.
    const std::string fp = hex64(in.plan->model_fingerprint);
    if (!m.no_model)
      throw UsageError(
          fmt::format("{} was made with model {} (its model_fingerprint): give --model MODEL (or "
                      "--model-ref plan if lancio-rt holds it); --no-model runs it without in-loop "
                      "prediction",
                      plan_path, fp));
    fmt::print(
        err,
        "lancio: WARNING: --no-model: {} names model {}, and runs WITHOUT it: no in-loop prediction, no "
        "model-deviation or predicted-safety-zone check by the model\n",
        plan_path, fp);
  }
  return in;
}

// The telemetry recorder of `run`: a second connection subscribed to the stream, written as CSV (the columns
// of lancio-rt's own telemetry CSV export).
class TelemetryRecorder {
 public:
  TelemetryRecorder(const Endpoint& endpoint, const std::string& path) : path_(path) {
    file_ = std::fopen(path.c_str(), "w");
    if (!file_) throw std::runtime_error(path + ": cannot open for writing");
    std::string h = "tick,time_s,state,phase,fault,plan_step,flags,ball_state";
    for (int j = 0; j < robot::kArmJoints; ++j) h += fmt::format(",cmd{}", j);
    for (int j = 0; j < robot::kArmJoints; ++j) h += fmt::format(",q{}_deg", j);
    for (const char* name : {"palm", "pred", "plan", "ball"})
      for (const char* a : {"x", "y", "z"}) h += fmt::format(",{}_{}", name, a);
    for (int j = 0; j < robot::kArmJoints; ++j) h += fmt::format(",corr{}", j);
    for (const char* a : {"x", "y", "z"}) h += fmt::format(",ref_{}", a);
    std::fprintf(file_, "%s\n", h.c_str());
    // The stream with the correction (version 2); a controller older than it refuses the one-byte subscribe
    // (malformed) and may close the connection: subscribe again the old way (the correction columns stay
    // NaN).
    const std::uint8_t v2[1] = {command::kTelemetryVersion};
    Answer a;
    try {
      connection_ = std::make_unique<Connection>(endpoint);
      a = connection_->request(command::Type::subscribe, v2);
    } catch (const ProtocolError&) {
      a.code = command::ResultCode::malformed;
    } catch (const ConnectError&) {
      a.code = command::ResultCode::malformed;
    }
    if (a.code == command::ResultCode::malformed) {
      connection_ = std::make_unique<Connection>(endpoint);
      a = connection_->request(command::Type::subscribe);
    }
    if (!a.accepted()) throw std::runtime_error("telemetry subscription refused: " + a.reason);
    thread_ = std::thread([this] { run(); });
  }
  ~TelemetryRecorder() { stop(); }
  void stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
    if (file_) std::fclose(file_);
    file_ = nullptr;
  }
  std::uint64_t records() const { return records_.load(); }
  std::uint64_t dropped() const { return dropped_.load(); }
  const std::string& error() const { return error_; }

 private:
  void run() {
    try {
      while (!stop_.load()) {
        auto t = connection_->next_telemetry(std::chrono::milliseconds(50));
        if (!t) continue;
        write(*t);
      }
      // Drain what already arrived.
      while (auto t = connection_->next_telemetry(std::chrono::milliseconds(0))) write(*t);
    } catch (const std::exception& e) {
      error_ = e.what();
    }
  }
  void write(const command::TelemetrySample& t) {
    auto num = [](double v) { return std::isnan(v) ? std::string("nan") : fmt::format("{:.9g}", v); };
    std::string s = fmt::format("{},{:.6f},{},{},{},{},{},{}", t.tick, static_cast<double>(t.time_ns) * 1e-9,
                                t.state, t.phase, t.fault, t.plan_step, t.flags, t.ball_state);
    for (double v : t.commands) {
      s += ',';
      s += num(v);
    }
    for (double v : t.joint_deg) {
      s += ',';
      s += num(v);
    }
    for (const auto* v3 : {&t.measured_palm, &t.predicted_palm, &t.plan_palm, &t.ball})
      for (double v : *v3) {
        s += ',';
        s += num(v);
      }
    for (double v : t.correction) {
      s += ',';
      s += num(v);
    }
    for (double v : t.reference) {
      s += ',';
      s += num(v);
    }
    std::fprintf(file_, "%s\n", s.c_str());
    records_.fetch_add(1);
    dropped_.store(t.dropped);
  }
  std::string path_;
  std::FILE* file_ = nullptr;
  std::unique_ptr<Connection> connection_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> records_{0}, dropped_{0};
  std::string error_;
};

ExitCode cmd_run(const Globals& g, std::ostream& out, std::ostream& err, const std::string& plan_path,
                 const ModelArgs& m, const std::string& telemetry_path, double run_timeout_s, double poll_s) {
  auto in = read_upload(plan_path, m, err);
  const Endpoint endpoint = endpoint_of(g);
  Connection c(endpoint);
  std::unique_ptr<TelemetryRecorder> recorder;
  if (!telemetry_path.empty()) recorder = std::make_unique<TelemetryRecorder>(endpoint, telemetry_path);

  auto refused = [&](const Answer& a) {
    if (recorder) recorder->stop();
    return report(g, out, err, a);
  };
  const Answer up = c.upload(in.plan_bytes, in.source, in.model_bytes, in.reference);
  if (!up.accepted()) return refused(up);
  const Answer st = c.request(command::Type::start);
  if (!st.accepted()) return refused(st);

  const double duration = in.plan->steps * in.plan->dt_us * 1e-6;
  const double limit = run_timeout_s > 0 ? run_timeout_s : duration + 60.0;
  const auto t0 = std::chrono::steady_clock::now();
  g_interrupted.store(false);
  auto old_handler = std::signal(SIGINT, on_sigint);
  std::string outcome;
  command::StatusInfo s = st.status;
  bool seen_running = std::string_view(command::text_of(s.state_name)) == "running";
  const std::uint64_t start_tick = s.tick;
  for (;;) {
    const std::string_view state = command::text_of(s.state_name);
    if (state == "running") seen_running = true;
    if (state == "fault") {
      outcome = "fault";
      break;
    }
    if (state == "stopped") {
      outcome = "stopped";
      break;
    }
    // Done once the plan has run: seen running, or (should the start answer predate the loop's switch to
    // running) half a second of ticks later still not running.
    if ((state == "holding" || state == "ready") && (seen_running || s.tick >= start_tick + 50)) {
      outcome = "done";
      break;
    }
    if (g_interrupted.load()) {
      outcome = "interrupted";
      s = c.request(command::Type::abort).status;
      break;
    }
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > limit) {
      outcome = "timeout";
      s = c.request(command::Type::abort).status;
      break;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(poll_s));
    s = c.request(command::Type::status).status;
  }
  std::signal(SIGINT, old_handler);
  if (recorder) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the writer's last batch
    recorder->stop();
  }

  // The result: the final palm against the target (reach), or the landed ball against it (throw, HIL).
  const auto& target = in.plan->target;
  auto dist = [&](const std::array<double, 3>& p) {
    return std::hypot(p[0] - target[0], p[1] - target[1], p[2] - target[2]);
  };
  std::optional<double> error_m;
  std::string measured;
  if (in.plan->has_release()) {
    if (s.ball_known && s.ball_state == 2) error_m = dist(s.ball), measured = "ball";
  } else if (s.palm_valid) {
    error_m = dist(s.measured_palm), measured = "palm";
  }
  const bool ok = outcome == "done";
  if (g.json) {
    json j;
    j["outcome"] = outcome;
    j["plan"] = plan_path;
    j["plan_fingerprint"] = hex64(plan_fingerprint(in.plan_bytes));
    j["steps"] = in.plan->steps;
    j["ticks"] = s.tick - start_tick;
    j["target"] = json::array({target[0], target[1], target[2]});
    j["final_palm"] = vec3_or_null(s.palm_valid, s.measured_palm);
    j["ball"] = vec3_or_null(s.ball_known, s.ball);
    j["measured"] = measured.empty() ? json(nullptr) : json(measured);
    j["error_mm"] = error_m ? json(*error_m * 1000.0) : json(nullptr);
    j["success"] = error_m ? json(ok && *error_m <= kSuccessToleranceM) : json(nullptr);
    j["fault"] = s.fault ? json(std::string(command::text_of(s.fault_name))) : json(nullptr);
    j["fault_reason"] = std::string(command::text_of(s.fault_reason));
    if (recorder)
      j["telemetry"] = {{"file", telemetry_path},
                        {"records", recorder->records()},
                        {"dropped", recorder->dropped()},
                        {"error", recorder->error().empty() ? json(nullptr) : json(recorder->error())}};
    j["status"] = status_json(s);
    out << j.dump(2) << "\n";
  } else {
    fmt::print(out, "{}: {} ({} steps, {} ticks)\n", plan_path, outcome, in.plan->steps, s.tick - start_tick);
    if (s.fault)
      fmt::print(out, "fault: {}: {}\n", command::text_of(s.fault_name), command::text_of(s.fault_reason));
    fmt::print(out, "target: {}\n", vec_text(target));
    if (s.palm_valid) fmt::print(out, "final palm: {}\n", vec_text(s.measured_palm));
    if (s.ball_known) fmt::print(out, "ball: {}\n", vec_text(s.ball));
    if (error_m)
      fmt::print(out, "error ({}): {:.1f} mm ({})\n", measured, *error_m * 1000.0,
                 *error_m <= kSuccessToleranceM ? "within 9 mm" : "beyond 9 mm");
    if (recorder) {
      fmt::print(out, "telemetry: {} records to {}", recorder->records(), telemetry_path);
      if (recorder->dropped()) fmt::print(out, " ({} dropped)", recorder->dropped());
      fmt::print(out, "\n");
      if (!recorder->error().empty()) fmt::print(err, "telemetry: {}\n", recorder->error());
    }
  }
  return ok ? ExitCode::ok : ExitCode::refused;
}

// ---- the controller commands: upload, start, abort, status, reset, run ----
struct ControllerArgs {
  ModelArgs model;
  std::string plan_path, telemetry_path;
  double run_timeout = 0, poll_s = 0.05;
  double wait_ready_s = 0;  // status --wait-ready
};

void add_controller_commands(Commands& commands, const Globals& g, ControllerArgs& a) {
  CLI::App& app = commands.root();
  auto* upload =
      commands.add(app, "upload", "upload a plan (and its model) to lancio-rt", [&g, &a](const Context& c) {
        auto in = read_upload(a.plan_path, a.model, c.err);
        Connection connection(c.endpoint());
        return report(g, c.out, c.err,
                      connection.upload(in.plan_bytes, in.source, in.model_bytes, in.reference));
      });
  upload->add_option("PLAN", a.plan_path, "plan file")->required()->check(CLI::ExistingFile);
  auto* model_opt = upload->add_option("--model", a.model.model_path, "send this model with the plan")
                        ->check(CLI::ExistingFile);
  auto* model_ref_opt = upload
                            ->add_option("--model-ref", a.model.model_ref,
                                         "use a model lancio-rt holds: FINGERPRINT (hex) or 'plan'")
                            ->excludes(model_opt);
  upload
      ->add_flag("--no-model", a.model.no_model,
                 "upload a plan that names a model without it: no in-loop prediction (refused otherwise)")
      ->excludes(model_opt)
      ->excludes(model_ref_opt);

  auto simple = [&g](command::Type type) {
    return [&g, type](const Context& c) {
      Connection connection(c.endpoint());
      return report(g, c.out, c.err, connection.request(type));
    };
  };
  commands.add(app, "start", "run the uploaded plan", simple(command::Type::start));
  commands.add(app, "abort", "stop the running plan (hold position)", simple(command::Type::abort));
  auto* status = commands.add(app, "status", "print lancio-rt's state", [&g, &a](const Context& c) {
    return cmd_status(g, a.wait_ready_s, c.out, c.err);
  });
  status
      ->add_option(
          "--wait-ready", a.wait_ready_s,
          "first wait up to SECONDS until lancio-rt answers and is up (ready, holding, or running a plan), "
          "as lancio stack waits for it: exit 3 if it is not, 1 if it faulted on the way")
      ->check(CLI::PositiveNumber);
  commands.add(app, "reset", "clear a latched fault", simple(command::Type::reset));

  auto* run = commands.add(
      app, "run", "upload PLAN, start it, wait for the end, print the outcome", [&g, &a](const Context& c) {
        return cmd_run(g, c.out, c.err, a.plan_path, a.model, a.telemetry_path, a.run_timeout, a.poll_s);
      });
  run->add_option("PLAN", a.plan_path, "plan file")->required()->check(CLI::ExistingFile);
  auto* run_model = run->add_option("--model", a.model.model_path, "send this model with the plan")
                        ->check(CLI::ExistingFile);
  auto* run_model_ref = run->add_option("--model-ref", a.model.model_ref,
                                        "use a model lancio-rt holds: FINGERPRINT (hex) or 'plan'")
                            ->excludes(run_model);
  run->add_flag("--no-model", a.model.no_model,
                "run a plan that names a model without it: no in-loop prediction (refused otherwise)")
      ->excludes(run_model)
      ->excludes(run_model_ref);
  run->add_option("--telemetry", a.telemetry_path, "save the run's telemetry as CSV");
  run->add_option("--run-timeout", a.run_timeout, "seconds before aborting (default: plan duration + 60)");
  run->add_option("--poll", a.poll_s, "status poll period, s")->check(CLI::Range(0.001, 10.0));
}

// ---- plan and model files: inspect, plan import ----
struct FileArgs {
  std::string inspect_path;
  bool full = false;
  std::string csv_path, out_path, modes_text, target_text, correction_text;
  ImportOptions import_options;
};

ExitCode cmd_import(const FileArgs& a, const Context& c) {
  ImportOptions options = a.import_options;
  try {
    if (!a.modes_text.empty()) options.modes = parse_modes(a.modes_text);
    if (!a.target_text.empty()) options.target = parse_vector3(a.target_text, "--target");
    if (!a.correction_text.empty()) options.correction = parse_correction(a.correction_text);
  } catch (const ImportError& e) {
    throw UsageError(e.what());
  }
  const auto bytes = read_file(a.csv_path);
  const auto p = import_csv(std::string(bytes.begin(), bytes.end()), a.csv_path, options);
  const auto plan_bytes = serialize_plan(*p);
  write_file(a.out_path, plan_bytes);
  if (c.json) {
    c.out << inspect_bytes(plan_bytes, a.out_path).dump(2) << "\n";
  } else {
    fmt::print(
        c.out, "{}: {} steps, dt {} s, {} -> {}\n", a.out_path, p->steps, p->dt_us * 1e-6,
        p->has_release() ? fmt::format("release at step {}", p->release_step) : std::string("no release"),
        hex64(plan_fingerprint(plan_bytes)));
  }
  return ExitCode::ok;
}

void add_file_commands(Commands& commands, FileArgs& a) {
  auto* inspect =
      commands.add(commands.root(), "inspect", "print a plan or model file as JSON", [&a](const Context& c) {
        c.out << inspect_bytes(read_file(a.inspect_path), a.inspect_path, a.full).dump(2) << "\n";
        return ExitCode::ok;
      });
  inspect->add_option("FILE", a.inspect_path, "plan (LNCP) or model (LNCM) file")
      ->required()
      ->check(CLI::ExistingFile);
  inspect->add_flag("--full", a.full, "also every step (plan) or weight (model)");

  CLI::App* plan_cmd = commands.group(commands.root(), "plan", "plan files");
  auto* import =
      commands.add(*plan_cmd, "import", "build a plan from per-step commands in a CSV (plans made elsewhere)",
                   [&a](const Context& c) { return cmd_import(a, c); });
  import->add_option("CSV", a.csv_path, "rows: step,c0..c6[,px,py,pz]")->required()->check(CLI::ExistingFile);
  import->add_option("--out", a.out_path, "plan file to write")->required();
  import->add_option("--modes", a.modes_text,
                     "7 joint modes, v (velocity, deg/s) or t (torque, Nm); default all v");
  import->add_option("--release-step", a.import_options.release_step,
                     "step at which the ball leaves the hand");
  import->add_option(
      "--lead", a.import_options.lead_s,
      fmt::format("hand-open lead before the release step, s (default {})", robot::kHandOpenLeadS));
  import->add_option("--dt", a.import_options.dt_s, "plan step, s (default 0.01)");
  import->add_option("--target", a.target_text, "x,y,z target, m (default: the last predicted palm)");
  import->add_option(
      "--correction", a.correction_text,
      "auto | on | off: whether lancio-rt may correct the plan online toward its px,py,pz (default "
      "auto: an imported plan is not corrected)");
}

// ---- planning: plan reach, plan throw, plan bench (through a learned model) ----
struct PlanArgs {
  planner::CliArgs planner;
  std::string bench_targets, bench_knots = "0,10";
};

// `plan bench` over the experiments' targets: Table 4.1 (or --targets, read and checked by host/experiment)
// and the five floor targets of a throw experiment.
ExitCode cmd_plan_bench(const PlanArgs& a, const Context& c) {
  auto named = [](const std::vector<experiment::ReachTarget>& ts) {
    std::vector<planner::NamedPoint> v;
    for (const auto& t : ts) v.push_back({t.name, t.xyz});
    return v;
  };
  const auto& pa = a.planner;
  const auto reach = named(a.bench_targets.empty() ? experiment::thesis_targets()
                                                   : experiment::read_targets_csv(a.bench_targets));
  const planner::Vec3 setup = pa.config_path.empty() ? planner::Limits{}.setup_palm
                                                     : planner::limits_from_config(pa.config_path).setup_palm;
  return planner::cli_plan_bench(pa, reach, named(experiment::default_throw_targets(setup)), a.bench_knots,
                                 c.json, c.out, c.err);
}

void add_plan_commands(Commands& commands, PlanArgs& a) {
  planner::CliArgs& pa = a.planner;
  auto add_common = [&pa](CLI::App* c, const char* default_steps) {
    c->add_option("--model", pa.model_path, "model file (LNCM, narx or lstm)")
        ->required()
        ->check(CLI::ExistingFile);
    c->add_option("--config", pa.config_path,
                  "lancio-rt's TOML configuration: command bounds, limits, safety zone");
    c->add_option("--horizon", pa.horizon_s, std::string("horizon, s (default ") + default_steps + " steps)");
    c->add_option("--steps", pa.steps, "horizon in 10 ms steps (instead of --horizon)");
    c->add_option("--beta", pa.beta, "weight of the command variation (default 0.005 NARX, 0.001 LSTM)");
    c->add_option("--algorithm", pa.algorithm, "slsqp | ccsaq | mma | lbfgs")->capture_default_str();
    c->add_option("--knots", pa.knots,
                  "command knots per joint, linearly interpolated (0: one per step; default 10)");
    c->add_option("--joints", pa.joints, "joints the plan moves, e.g. 0,1,3")->capture_default_str();
    c->add_option("--max-command-deg-s", pa.max_command_deg_s, "also bound every command by this, deg/s");
    c->add_option("--model-range", pa.model_range_sigma,
                  "bound commands to |offset| + this * scale of the model's input normalisation (0: off)")
        ->capture_default_str();
    c->add_option("--max-evaluations", pa.max_evaluations, "objective evaluations (default 400)");
    c->add_option("--max-palm-speed", pa.max_palm_speed_m_s,
                  "keep the predicted palm slower than this, m/s (0: off): the model is only right where it "
                  "was trained")
        ->capture_default_str();
    c->add_option("--max-seconds", pa.max_seconds, "wall-time limit of the optimisation (default 120)");
    c->add_flag("--rest-ends", pa.rest_ends,
                "the command variation also counts the steps from rest and back to rest (default: eq. 2.15 "
                "as written)");
    c->add_flag("--quiet", pa.quiet, "no progress lines");
  };
  CLI::App* plan_cmd = commands.group(commands.root(), "plan", "plan files");
  auto* reach_cmd =
      commands.add(*plan_cmd, "reach", "plan a reach: the palm at TARGET at the end of the horizon",
                   [&pa](const Context& c) { return planner::cli_plan_reach(pa, c.json, c.out, c.err); });
  add_common(reach_cmd, "100");
  reach_cmd->add_option("--target", pa.target, "x,y,z, m (world frame)")->required();
  reach_cmd->add_option("--out", pa.out_path, "plan file to write (and PLAN.json)")->required();
  reach_cmd->add_option("--tolerance", pa.tolerance_m,
                        "refuse above this predicted final error, m (default 0.009)");
  reach_cmd->add_flag("--force", pa.force, "write the plan even if the target is refused");
  auto* throw_cmd =
      commands.add(*plan_cmd, "throw", "plan a throw: release the ball so that it flies to TARGET",
                   [&pa](const Context& c) { return planner::cli_plan_throw(pa, c.json, c.out, c.err); });
  add_common(throw_cmd, "100");
  throw_cmd->add_option("--target", pa.target, "x,y,z, m (world frame; Y = 0 is the floor)")->required();
  throw_cmd->add_option("--out", pa.out_path, "plan file to write (and PLAN.json)")->required();
  throw_cmd
      ->add_option(
          "--planner", pa.planner,
          "primitive (default: a throw primitive robust to the hand's release delay, from --config) or "
          "knots (per-knot commands: the thesis's formulation)")
      ->check(CLI::IsMember({"primitive", "knots"}));
  throw_cmd->add_option(
      "--envelope", pa.envelope_path,
      "lancio throw envelope's envelope.json: a target outside it is refused, its nearest throw is "
      "the guess");
  throw_cmd->add_option("--primitive", pa.primitive_path, "start from this throw primitive (JSON) instead");
  throw_cmd->add_flag("--no-calibration", pa.no_calibration,
                      "ignore the landing calibration in the model file");
  throw_cmd->add_option("--ball-offset", pa.ball_offset,
                        "knots: ball centre - palm centre while held, x,y,z m (default 0)");
  throw_cmd->add_option("--lead", pa.lead_s, "hand-open lead before the release step, s")
      ->capture_default_str();
  throw_cmd
      ->add_option(
          "--delay", pa.delay_s,
          "knots: expected hand-open command to ball release, s (primitive: [hand] release_delay_* of "
          "--config)")
      ->capture_default_str();
  throw_cmd->add_option("--tolerance", pa.tolerance_m, "refuse above this predicted miss, m (default 0.05)");
  throw_cmd->add_flag("--force", pa.force, "write the plan even if the target is refused");
  auto* bench_cmd =
      commands.add(*plan_cmd, "bench", "reach plan wall time per horizon, algorithm and parametrisation",
                   [&a](const Context& c) { return cmd_plan_bench(a, c); });
  add_common(bench_cmd, "50, 100 and 200");
  bench_cmd->add_option("--targets", a.bench_targets, "CSV name,x,y,z (default: the thesis's ten)")
      ->check(CLI::ExistingFile);
  bench_cmd->add_option("--knots-list", a.bench_knots, "parametrisations to compare (0 = per step)")
      ->capture_default_str();
}

}  // namespace

ExitCode cli_main(int argc, char** argv, std::ostream& out, std::ostream& err) {
  CLI::App app{"lancio: the workstation CLI of the lancio controller (plans, models, lancio-rt)", "lancio"};
  app.require_subcommand(1);
  app.fallthrough();
  app.footer(
      "Exit codes: 0 ok, 1 refused / fault / bad input file, 2 usage, 3 cannot connect, 130 interrupted.\n"
      "The controller: --socket PATH (default /run/lancio/lancio-rt.sock, $LANCIO_SOCKET), or --tcp "
      "HOST:PORT with\n"
      "--key FILE ($LANCIO_TCP, $LANCIO_KEY).");
  Globals g;
  app.add_option("--socket", g.socket, "lancio-rt's UNIX socket")->envname("LANCIO_SOCKET");
  app.add_option("--tcp", g.tcp, "HOST:PORT: talk to lancio-rt over TCP (needs --key)")
      ->envname("LANCIO_TCP");
  app.add_option("--key", g.key_path, "key file (32 raw bytes or 64 hex chars, not readable by others)")
      ->envname("LANCIO_KEY");
  app.add_option("--state-dir", g.state_dir, "where sequence counters live (default ~/.local/state/lancio)");
  app.add_option("--timeout", g.timeout_s, "seconds to wait for each answer")->check(CLI::PositiveNumber);
  app.add_flag("--json", g.json, "print results as JSON");

  // Every verb, in the order of `lancio --help`: the controller's, the files', planning, learning, the jobs.
  Commands commands(app);
  ControllerArgs controller_args;
  add_controller_commands(commands, g, controller_args);
  FileArgs file_args;
  add_file_commands(commands, file_args);
  PlanArgs plan_args;
  add_plan_commands(commands, plan_args);
  LearningArgs learning_args;
  add_learning(commands, learning_args);
  lstm::TrainLstmArgs train_lstm_args;
  lstm::add_train_lstm(commands, train_lstm_args);
  select::SelectArgs select_args;
  select::add_select(commands, select_args);
  babble::BabbleArgs babble_args;
  babble::add_babble(commands, babble_args);
  experiment::ExperimentArgs experiment_args;
  experiment::add_experiment(commands, experiment_args);
  experiment::ThrowJobArgs throw_job_args;
  experiment::add_throw_jobs(commands, throw_job_args);
  experiment::StackArgs stack_args;
  experiment::add_stack(commands, stack_args);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e, out, err) == 0 ? ExitCode::ok : ExitCode::usage;
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e, out, err) == 0 ? ExitCode::ok : ExitCode::usage;
  } catch (const CLI::ParseError& e) {
    app.exit(e, out, err);
    return ExitCode::usage;
  }

  const Context context{g.json, out, err, [&g] { return endpoint_of(g); }};
  try {
    const Commands::Run* run = commands.selected();
    if (run == nullptr) return ExitCode::usage;  // CLI11 requires a verb: not reached
    return (*run)(context);
  } catch (const UsageError& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return ExitCode::usage;
  } catch (const std::invalid_argument& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return ExitCode::usage;
  } catch (const ConnectError& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return ExitCode::cannot_connect;
  } catch (const ProtocolError& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return ExitCode::cannot_connect;
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: {}\n", e.what());
    return ExitCode::refused;
  }
}

}  // namespace lancio::host
