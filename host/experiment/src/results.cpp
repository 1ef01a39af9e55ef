// results.json: the runs of an experiment, written atomically after every run and read back on --resume and
// for the report.
#include <fcntl.h>
#include <unistd.h>

#include <fmt/format.h>
#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {

namespace {

using json = nlohmann::json;
constexpr const char* kFormat = "lancio-experiment-results";
constexpr int kVersion = 1;

std::string hex64(std::uint64_t v) {
  return fmt::format("{:016x}", v);
}

json vec(const Vec3& v) {
  return json::array({v[0], v[1], v[2]});
}
json opt_vec(const std::optional<Vec3>& v) {
  return v ? vec(*v) : json(nullptr);
}
template <typename T>
json opt(const std::optional<T>& v) {
  return v ? json(*v) : json(nullptr);
}
json target_json(const ReachTarget& t) {
  return {{"name", t.name}, {"xyz", vec(t.xyz)}};
}

json trajectory_json(const Trajectory& t) {
  json p = json::array(), a = json::array();
  for (const auto& v : t.predicted) p.push_back(vec(v));
  for (const auto& v : t.actual) a.push_back(opt_vec(v));
  return {{"predicted", p}, {"actual", a}};
}

json planned_json(const Planned& p) {
  return {{"file", p.plan_file},
          {"seconds", p.seconds},
          {"evaluations", p.evaluations},
          {"nlopt_result", p.nlopt_result},
          {"cost", p.cost},
          {"beta", p.beta},
          {"warnings", p.warnings},
          {"refused", p.refused.empty() ? json(nullptr) : json(p.refused)}};
}

json executed_json(const Executed& e) {
  return {{"outcome", e.outcome},
          {"message", e.message},
          {"fault", e.fault.empty() ? json(nullptr) : json(e.fault)},
          {"fault_reason", e.fault_reason},
          {"first_step_tick", e.first_step_tick},
          {"last_step_tick", e.last_step_tick},
          {"steps_seen", e.steps_seen},
          {"telemetry_dropped", e.telemetry_dropped},
          {"can_frames", e.can_frames},
          {"can_dropped", e.can_dropped},
          {"can_log", e.can_log.empty() ? json(nullptr) : json(e.can_log)},
          {"sim_seed", e.sim_seed},
          {"wall_s", e.wall_s}};
}

json reach_json(const ReachRun& r) {
  return {{"id", r.id},
          {"model", r.model},
          {"model_fingerprint", hex64(r.model_fingerprint)},
          {"target", target_json(r.target)},
          {"steps", r.steps},
          {"plan", planned_json(r.planned)},
          {"predicted_error_m", r.predicted_error_m},
          {"predicted_final", vec(r.predicted_final)},
          {"execution", executed_json(r.executed)},
          {"source", r.source.empty() ? json(nullptr) : json(r.source)},
          {"reached", opt_vec(r.reached)},
          {"error_m", opt(r.error_m)},
          {"error_yz_m", opt(r.error_yz_m)},
          {"success", r.success},
          {"settled", opt_vec(r.settled)},
          {"settled_error_m", opt(r.settled_error_m)},
          {"trajectory", trajectory_json(r.trajectory)}};
}

json throw_json(const ThrowRun& r) {
  return {{"id", r.id},
          {"model", r.model},
          {"model_fingerprint", hex64(r.model_fingerprint)},
          {"target", target_json(r.target)},
          {"steps", r.steps},
          {"plan", planned_json(r.planned)},
          {"leave_step", r.leave_step},
          {"release_step", r.release_step},
          {"release_point", vec(r.release_point)},
          {"release_velocity", vec(r.release_velocity)},
          {"predicted_landing", vec(r.predicted_landing)},
          {"predicted_miss_m", r.predicted_miss_m},
          {"flight_time_s", r.flight_time_s},
          {"lead_s", r.lead_s},
          {"execution", executed_json(r.executed)},
          {"hand_open_tick", opt(r.hand_open_tick)},
          {"hand_open_frames", r.hand_open_frames},
          {"release_step_tick", opt(r.release_step_tick)},
          {"flying_tick", opt(r.flying_tick)},
          {"landed_tick", opt(r.landed_tick)},
          {"lead_ticks", opt(r.lead_ticks)},
          {"delay_ticks", opt(r.delay_ticks)},
          {"measured_lead_s", r.lead_ticks ? json(*r.lead_ticks * kTickS) : json(nullptr)},
          {"measured_delay_s", r.delay_ticks ? json(*r.delay_ticks * kTickS) : json(nullptr)},
          {"ball_release_point", opt_vec(r.ball_release_point)},
          {"landing", opt_vec(r.landing)},
          {"landing_error_m", opt(r.landing_error_m)},
          {"source", r.source.empty() ? json(nullptr) : json(r.source)},
          {"trajectory", trajectory_json(r.trajectory)},
          {"planner", r.planner},
          {"hand_open_step", r.hand_open_step},
          {"expected_miss_m", r.expected_miss_m},
          {"landing_spread_m", r.landing_spread_m},
          {"calibrated", r.calibrated},
          {"path_residual_throws", r.path_residual_throws},
          {"family", r.family ? json(*r.family) : json(nullptr)},
          {"envelope_distance_m", opt(r.envelope_distance_m)},
          {"release_time_s", opt(r.release_time_s)},
          {"release_delay_s", opt(r.release_delay_s)},
          {"ball_release_velocity", opt_vec(r.ball_release_velocity)},
          {"palm_release_velocity", opt_vec(r.palm_release_velocity)},
          {"model_release_point", opt_vec(r.model_release_point)},
          {"model_release_velocity", opt_vec(r.model_release_velocity)},
          {"model_landing", opt_vec(r.model_landing)},
          {"planned_landing_at_release", opt_vec(r.planned_landing_at_release)},
          {"ballistic_landing", opt_vec(r.ballistic_landing)},
          {"model_error_m", opt(r.model_error_m)},
          {"timing_error_m", opt(r.timing_error_m)},
          {"arm_landing_spread_m", opt(r.arm_landing_spread_m)},
          {"arm_within_5cm_share", opt(r.arm_within_5cm_share)},
          {"release_velocity_error_m_s", opt(r.release_velocity_error_m_s)},
          {"ball_path", [&] {
             json a = json::array();
             for (const auto& v : r.ball_path) a.push_back(vec(v));
             return a;
           }()}};
}

// ---- reading back: every access names the field at fault ----
class Reader {
 public:
  explicit Reader(std::string file) : file_(std::move(file)) {}
  [[noreturn]] void fail(const std::string& where, const std::string& what) const {
    throw InputError(fmt::format("{}: {}: {}", file_, where, what));
  }
  const json& field(const json& j, const std::string& where, const char* key) const {
    if (!j.is_object()) fail(where, "not an object");
    const auto it = j.find(key);
    if (it == j.end()) fail(where + "." + key, "missing");
    return *it;
  }
  std::string str(const json& j, const std::string& where, const char* key) const {
    const json& v = field(j, where, key);
    if (v.is_null()) return "";
    if (!v.is_string()) fail(where + "." + key, "not a string");
    return v.get<std::string>();
  }
  double num(const json& j, const std::string& where, const char* key) const {
    const json& v = field(j, where, key);
    if (!v.is_number()) fail(where + "." + key, "not a number");
    return v.get<double>();
  }
  template <typename T>
  T integer(const json& j, const std::string& where, const char* key) const {
    const json& v = field(j, where, key);
    if (!v.is_number_integer()) fail(where + "." + key, "not an integer");
    return v.get<T>();
  }
  template <typename T>
  std::optional<T> opt_integer(const json& j, const std::string& where, const char* key) const {
    if (field(j, where, key).is_null()) return std::nullopt;
    return integer<T>(j, where, key);
  }
  std::optional<double> opt_num(const json& j, const std::string& where, const char* key) const {
    if (field(j, where, key).is_null()) return std::nullopt;
    return num(j, where, key);
  }
  bool boolean(const json& j, const std::string& where, const char* key) const {
    const json& v = field(j, where, key);
    if (!v.is_boolean()) fail(where + "." + key, "not true/false");
    return v.get<bool>();
  }
  Vec3 vec3(const json& v, const std::string& where) const {
    if (!v.is_array() || v.size() != 3) fail(where, "not [x, y, z]");
    Vec3 out{};
    for (std::size_t i = 0; i < 3; ++i) {
      if (!v[i].is_number()) fail(where, "not [x, y, z]");
      out[i] = v[i].get<double>();
    }
    return out;
  }
  Vec3 vec3(const json& j, const std::string& where, const char* key) const {
    return vec3(field(j, where, key), where + "." + key);
  }
  std::optional<Vec3> opt_vec3(const json& j, const std::string& where, const char* key) const {
    if (field(j, where, key).is_null()) return std::nullopt;
    return vec3(j, where, key);
  }
  std::uint64_t fingerprint(const json& j, const std::string& where, const char* key) const {
    const std::string s = str(j, where, key);
    char* end = nullptr;
    const std::uint64_t v = std::strtoull(s.c_str(), &end, 16);
    if (s.size() != 16 || *end != '\0') fail(where + "." + key, "not a 16-hex-digit fingerprint");
    return v;
  }
  ReachTarget target(const json& j, const std::string& where) const {
    const json& t = field(j, where, "target");
    return {str(t, where + ".target", "name"), vec3(t, where + ".target", "xyz")};
  }
  Trajectory trajectory(const json& j, const std::string& where) const {
    Trajectory tr;
    const json& t = field(j, where, "trajectory");
    const std::string w = where + ".trajectory";
    const json& p = field(t, w, "predicted");
    const json& a = field(t, w, "actual");
    if (!p.is_array()) fail(w + ".predicted", "not an array");
    if (!a.is_array()) fail(w + ".actual", "not an array");
    for (std::size_t i = 0; i < p.size(); ++i)
      tr.predicted.push_back(vec3(p[i], fmt::format("{}.predicted[{}]", w, i)));
    for (std::size_t i = 0; i < a.size(); ++i)
      tr.actual.push_back(a[i].is_null()
                              ? std::nullopt
                              : std::optional<Vec3>(vec3(a[i], fmt::format("{}.actual[{}]", w, i))));
    return tr;
  }
  Planned planned(const json& j, const std::string& where) const {
    const json& p = field(j, where, "plan");
    const std::string w = where + ".plan";
    Planned o;
    o.plan_file = str(p, w, "file");
    o.seconds = num(p, w, "seconds");
    o.evaluations = integer<int>(p, w, "evaluations");
    o.nlopt_result = str(p, w, "nlopt_result");
    o.cost = num(p, w, "cost");
    o.beta = num(p, w, "beta");
    const json& ws = field(p, w, "warnings");
    if (!ws.is_array()) fail(w + ".warnings", "not an array");
    for (const auto& s : ws) {
      if (!s.is_string()) fail(w + ".warnings", "not an array of strings");
      o.warnings.push_back(s.get<std::string>());
    }
    o.refused = str(p, w, "refused");
    return o;
  }
  Executed executed(const json& j, const std::string& where) const {
    const json& e = field(j, where, "execution");
    const std::string w = where + ".execution";
    Executed o;
    o.outcome = str(e, w, "outcome");
    o.message = str(e, w, "message");
    o.fault = str(e, w, "fault");
    o.fault_reason = str(e, w, "fault_reason");
    o.first_step_tick = integer<std::uint64_t>(e, w, "first_step_tick");
    o.last_step_tick = integer<std::uint64_t>(e, w, "last_step_tick");
    o.steps_seen = integer<int>(e, w, "steps_seen");
    o.telemetry_dropped = integer<std::uint64_t>(e, w, "telemetry_dropped");
    o.can_frames = integer<std::uint64_t>(e, w, "can_frames");
    o.can_dropped = integer<std::uint64_t>(e, w, "can_dropped");
    o.can_log = str(e, w, "can_log");
    o.sim_seed = integer<std::uint64_t>(e, w, "sim_seed");
    o.wall_s = num(e, w, "wall_s");
    return o;
  }
  std::map<std::string, std::string> settings(const json& j, const std::string& where) const {
    std::map<std::string, std::string> m;
    const json& s = field(j, where, "settings");
    if (!s.is_object()) fail(where + ".settings", "not an object");
    for (auto it = s.begin(); it != s.end(); ++it) {
      if (!it.value().is_string()) fail(where + ".settings." + it.key(), "not a string");
      m[it.key()] = it.value().get<std::string>();
    }
    return m;
  }

 private:
  std::string file_;
};

// Pretty JSON with the arrays of numbers (points, trajectories) on one line each: readable, and a 200-step
// run stays a few lines instead of thousands.
bool flat(const json& v) {
  if (!v.is_array()) return v.is_primitive();
  for (const auto& e : v)
    if (!(e.is_primitive() ||
          (e.is_array() && std::all_of(e.begin(), e.end(), [](const json& x) { return x.is_primitive(); }))))
      return false;
  return true;
}
void pretty(const json& v, int indent, std::string& out) {
  const std::string pad(static_cast<std::size_t>(indent + 1), ' '),
      end_pad(static_cast<std::size_t>(indent), ' ');
  if (v.is_object() && !v.empty()) {
    out += "{\n";
    bool first = true;
    for (auto it = v.begin(); it != v.end(); ++it) {
      if (!first) out += ",\n";
      first = false;
      out += pad + json(it.key()).dump() + ": ";
      pretty(it.value(), indent + 1, out);
    }
    out += "\n" + end_pad + "}";
  } else if (v.is_array() && !v.empty() && !flat(v)) {
    out += "[\n";
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (i) out += ",\n";
      out += pad;
      pretty(v[i], indent + 1, out);
    }
    out += "\n" + end_pad + "]";
  } else {
    out += v.dump();
  }
}

json settings_json(const std::map<std::string, std::string>& s) {
  json j = json::object();
  for (const auto& [k, v] : s) j[k] = v;
  return j;
}

}  // namespace

std::string to_json(const Results& r) {
  json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  j["models"] = json::array();
  for (const auto& m : r.models) {
    json one = {
        {"label", m.label}, {"file", m.file}, {"kind", m.kind}, {"fingerprint", hex64(m.fingerprint)}};
    if (!m.release_delay.empty()) one["release_delay"] = m.release_delay;
    j["models"].push_back(one);
  }
  json reach = json::array(), throws = json::array();
  for (const auto& run : r.reach) reach.push_back(reach_json(run));
  for (const auto& run : r.throws) throws.push_back(throw_json(run));
  j["reach"] = {{"settings", settings_json(r.reach_settings)}, {"stack", r.reach_stack}, {"runs", reach}};
  j["throw"] = {{"settings", settings_json(r.throw_settings)}, {"stack", r.throw_stack}, {"runs", throws}};
  std::string text;
  pretty(j, 0, text);
  return text + "\n";
}

Results read_results(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path + ": cannot open");
  std::stringstream ss;
  ss << f.rdbuf();
  return results_from_json(ss.str(), path);
}

Results results_from_json(std::string_view text, const std::string& file) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    throw InputError(fmt::format("{}: not JSON: {}", file, e.what()));
  }
  const Reader rd(file);
  if (!j.is_object() || !j.contains("format") || j["format"] != kFormat)
    throw InputError(file + ": not a lancio experiment results file (no \"format\": \"" + kFormat + "\")");
  if (rd.integer<int>(j, "results", "version") != kVersion)
    throw InputError(
        fmt::format("{}: version {} (this lancio reads version {})", file, j["version"].dump(), kVersion));
  Results r;
  const json& models = rd.field(j, "results", "models");
  if (!models.is_array()) rd.fail("models", "not an array");
  for (std::size_t i = 0; i < models.size(); ++i) {
    const std::string w = fmt::format("models[{}]", i);
    r.models.push_back({rd.str(models[i], w, "label"), rd.str(models[i], w, "file"),
                        rd.str(models[i], w, "kind"), rd.fingerprint(models[i], w, "fingerprint"),
                        models[i].contains("release_delay") ? rd.str(models[i], w, "release_delay") : ""});
  }
  const json& reach = rd.field(j, "results", "reach");
  r.reach_settings = rd.settings(reach, "reach");
  r.reach_stack = rd.str(reach, "reach", "stack");
  const json& reach_runs = rd.field(reach, "reach", "runs");
  if (!reach_runs.is_array()) rd.fail("reach.runs", "not an array");
  for (std::size_t i = 0; i < reach_runs.size(); ++i) {
    const json& x = reach_runs[i];
    const std::string w = fmt::format("reach.runs[{}]", i);
    ReachRun run;
    run.id = rd.str(x, w, "id");
    run.model = rd.str(x, w, "model");
    run.model_fingerprint = rd.fingerprint(x, w, "model_fingerprint");
    run.target = rd.target(x, w);
    run.steps = rd.integer<int>(x, w, "steps");
    run.planned = rd.planned(x, w);
    run.predicted_error_m = rd.num(x, w, "predicted_error_m");
    run.predicted_final = rd.vec3(x, w, "predicted_final");
    run.executed = rd.executed(x, w);
    run.source = rd.str(x, w, "source");
    run.reached = rd.opt_vec3(x, w, "reached");
    run.error_m = rd.opt_num(x, w, "error_m");
    run.error_yz_m = rd.opt_num(x, w, "error_yz_m");
    run.success = rd.boolean(x, w, "success");
    run.settled = rd.opt_vec3(x, w, "settled");
    run.settled_error_m = rd.opt_num(x, w, "settled_error_m");
    run.trajectory = rd.trajectory(x, w);
    r.reach.push_back(std::move(run));
  }
  const json& thr = rd.field(j, "results", "throw");
  r.throw_settings = rd.settings(thr, "throw");
  r.throw_stack = rd.str(thr, "throw", "stack");
  const json& throw_runs = rd.field(thr, "throw", "runs");
  if (!throw_runs.is_array()) rd.fail("throw.runs", "not an array");
  for (std::size_t i = 0; i < throw_runs.size(); ++i) {
    const json& x = throw_runs[i];
    const std::string w = fmt::format("throw.runs[{}]", i);
    ThrowRun run;
    run.id = rd.str(x, w, "id");
    run.model = rd.str(x, w, "model");
    run.model_fingerprint = rd.fingerprint(x, w, "model_fingerprint");
    run.target = rd.target(x, w);
    run.steps = rd.integer<int>(x, w, "steps");
    run.planned = rd.planned(x, w);
    run.leave_step = rd.integer<int>(x, w, "leave_step");
    run.release_step = rd.integer<int>(x, w, "release_step");
    run.release_point = rd.vec3(x, w, "release_point");
    run.release_velocity = rd.vec3(x, w, "release_velocity");
    run.predicted_landing = rd.vec3(x, w, "predicted_landing");
    run.predicted_miss_m = rd.num(x, w, "predicted_miss_m");
    run.flight_time_s = rd.num(x, w, "flight_time_s");
    run.lead_s = rd.num(x, w, "lead_s");
    run.executed = rd.executed(x, w);
    run.hand_open_tick = rd.opt_integer<std::uint64_t>(x, w, "hand_open_tick");
    run.hand_open_frames = rd.integer<int>(x, w, "hand_open_frames");
    run.release_step_tick = rd.opt_integer<std::uint64_t>(x, w, "release_step_tick");
    run.flying_tick = rd.opt_integer<std::uint64_t>(x, w, "flying_tick");
    run.landed_tick = rd.opt_integer<std::uint64_t>(x, w, "landed_tick");
    run.lead_ticks = rd.opt_integer<int>(x, w, "lead_ticks");
    run.delay_ticks = rd.opt_integer<int>(x, w, "delay_ticks");
    run.ball_release_point = rd.opt_vec3(x, w, "ball_release_point");
    run.landing = rd.opt_vec3(x, w, "landing");
    run.landing_error_m = rd.opt_num(x, w, "landing_error_m");
    run.source = rd.str(x, w, "source");
    run.trajectory = rd.trajectory(x, w);
    // The primitive planner's fields (results written before it have none: a knot plan).
    if (x.contains("planner")) {
      run.planner = rd.str(x, w, "planner");
      run.hand_open_step = rd.integer<int>(x, w, "hand_open_step");
      run.expected_miss_m = rd.num(x, w, "expected_miss_m");
      run.landing_spread_m = rd.num(x, w, "landing_spread_m");
      run.calibrated = rd.boolean(x, w, "calibrated");
      if (x.contains("family")) run.family = rd.opt_integer<int>(x, w, "family");  // absent: written before
      if (x.contains("path_residual_throws"))  // absent: written before it (none)
        run.path_residual_throws = rd.integer<int>(x, w, "path_residual_throws");
      run.envelope_distance_m = rd.opt_num(x, w, "envelope_distance_m");
      run.release_time_s = rd.opt_num(x, w, "release_time_s");
      run.release_delay_s = rd.opt_num(x, w, "release_delay_s");
      run.ball_release_velocity = rd.opt_vec3(x, w, "ball_release_velocity");
      run.palm_release_velocity = rd.opt_vec3(x, w, "palm_release_velocity");
      run.model_release_point = rd.opt_vec3(x, w, "model_release_point");
      run.model_release_velocity = rd.opt_vec3(x, w, "model_release_velocity");
      run.model_landing = rd.opt_vec3(x, w, "model_landing");
      run.planned_landing_at_release = rd.opt_vec3(x, w, "planned_landing_at_release");
      run.ballistic_landing = rd.opt_vec3(x, w, "ballistic_landing");
      run.model_error_m = rd.opt_num(x, w, "model_error_m");
      run.timing_error_m = rd.opt_num(x, w, "timing_error_m");
      if (x.contains("arm_landing_spread_m"))  // absent: written before it
        run.arm_landing_spread_m = rd.opt_num(x, w, "arm_landing_spread_m");
      if (x.contains("arm_within_5cm_share"))
        run.arm_within_5cm_share = rd.opt_num(x, w, "arm_within_5cm_share");
      run.release_velocity_error_m_s = rd.opt_num(x, w, "release_velocity_error_m_s");
      const json& bp = rd.field(x, w, "ball_path");
      if (!bp.is_array()) rd.fail(w + ".ball_path", "not an array");
      for (std::size_t b = 0; b < bp.size(); ++b)
        run.ball_path.push_back(rd.vec3(bp[b], fmt::format("{}.ball_path[{}]", w, b)));
    }
    r.throws.push_back(std::move(run));
  }
  return r;
}

void write_file_atomic(const std::string& path, std::string_view text) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error(fmt::format("{}: cannot open for writing: {}", tmp, std::strerror(errno)));
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = errno;
      ::close(fd);
      throw std::runtime_error(fmt::format("{}: write failed: {}", tmp, std::strerror(e)));
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0)
    throw std::runtime_error(fmt::format("{}: fsync failed: {}", tmp, std::strerror(errno)));
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error(fmt::format("{}: cannot rename into place: {}", path, std::strerror(errno)));
  // The rename itself is durable only once the directory is synced.
  const auto dir = std::filesystem::path(path).parent_path();
  const int dfd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    (void)::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace lancio::experiment
