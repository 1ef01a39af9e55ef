// `lancio throw envelope` and `lancio throw calibrate` (experiment.hpp): the throwing envelope measured on
// the stack, and the landing calibration learned from practice throws.
#include <fmt/format.h>
#include <fmt/ostream.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <numbers>
#include <ostream>
#include <sstream>

#include "internal.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/host/planner.hpp"
#include "lancio/host/throwing.hpp"

namespace lancio::experiment {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using detail::StackError;
using detail::UsageError;

using host::ExitCode;

// splitmix64: the practice targets depend on the seed only.
std::uint64_t mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
double uniform(std::uint64_t& state) {
  state = mix(state);
  return static_cast<double>(state >> 11) * 0x1.0p-53;
}

std::pair<double, double> parse_range(const std::string& text, const char* option) {
  const auto comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument("no comma");
    std::size_t used = 0;
    const double lo = std::stod(text.substr(0, comma), &used);
    const double hi = std::stod(text.substr(comma + 1));
    if (!(lo < hi)) throw std::invalid_argument("min >= max");
    return {lo, hi};
  } catch (const std::exception&) {
    throw UsageError(fmt::format("{}: expected MIN,MAX in m with MIN < MAX, not {}", option, text));
  }
}

detail::StackOptions stack_options(const ThrowJobArgs& a, const host::Endpoint& endpoint, std::ostream& err,
                                   const std::string& logs) {
  detail::StackOptions so = detail::stack_options_of(a, endpoint, logs, err);
  so.interrupted = detail::interrupted;
  return so;
}

planner::Limits limits_of(const ThrowJobArgs& a) {
  return a.config.empty() ? planner::Limits{} : planner::limits_from_config(a.config);
}

// The experiment directory of calibration round `round` (1-based) inside a `throw calibrate --out` directory:
// where calibrate writes each round and where `throw targets --practice` finds the practice targets.
fs::path calibrate_round_dir(const std::string& out, int round) {
  return fs::path(out) / fmt::format("round-{}", round);
}

// ---- the envelope
// --------------------------------------------------------------------------------------------
// The envelope a throw job works in: --envelope's file, else the one the model holds (mf, when read).
throwing::EnvelopeFile envelope_of(const ThrowJobArgs& a, const planner::ModelFile* mf) {
  if (!a.envelope.empty()) {
    try {
      return throwing::read_envelope(a.envelope);
    } catch (const std::invalid_argument& e) {
      throw InputError(std::string("--envelope ") + e.what());
    }
  }
  if (mf && mf->envelope) return *mf->envelope;
  throw UsageError(
      "--envelope: the model holds no envelope; measure one with `lancio throw envelope` and give its "
      "envelope.json");
}
// The targets practice (and held-out) targets keep away from: the default throw targets and --avoid's.
std::vector<ReachTarget> targets_to_avoid(const ThrowJobArgs& a, const Vec3& setup_palm) {
  std::vector<ReachTarget> avoid = default_throw_targets(setup_palm);
  if (!a.avoid_file.empty())
    for (const auto& t : read_targets_csv(a.avoid_file)) avoid.push_back(t);
  return avoid;
}
// The practice region: the bounding box (X min, X max, Z min, Z max) of the envelope cut to `ahead` and
// `side` (each MIN,MAX from the setup palm, m; none: all of it).
std::array<double, 4> region_box(const throwing::EnvelopeFile& e, const Vec3& setup_palm,
                                 const std::optional<std::pair<double, double>>& ahead,
                                 const std::optional<std::pair<double, double>>& side) {
  double xl = 1e9, xh = -1e9, zl = 1e9, zh = -1e9;
  for (const auto& p : e.envelope.boundary)
    xl = std::min(xl, p[0]), xh = std::max(xh, p[0]), zl = std::min(zl, p[1]), zh = std::max(zh, p[1]);
  if (ahead)
    zl = std::max(zl, setup_palm[2] + ahead->first), zh = std::min(zh, setup_palm[2] + ahead->second);
  if (side) xl = std::max(xl, setup_palm[0] + side->first), xh = std::min(xh, setup_palm[0] + side->second);
  return {xl, xh, zl, zh};
}
// Up to n points uniform in box inside the envelope at least margin inside its edge; spaced: at least
// min_distance from every target of avoid and from each other. Deterministic in seed.
std::vector<ReachTarget> draw_region_points(const throwing::EnvelopeFile& e, const std::array<double, 4>& box,
                                            double margin, double min_distance,
                                            const std::vector<ReachTarget>& avoid, int n, std::uint64_t seed,
                                            bool spaced, const std::string& prefix) {
  const auto [xl, xh, zl, zh] = box;
  std::uint64_t state = mix(seed);
  std::vector<ReachTarget> out;
  for (int tries = 0; static_cast<int>(out.size()) < n && tries < 200000; ++tries) {
    const Vec3 p{xl + (xh - xl) * uniform(state), e.envelope.plane_y, zl + (zh - zl) * uniform(state)};
    if (!(zh > zl) || !(xh > xl) || e.envelope.signed_distance({p[0], p[2]}) < margin) continue;
    auto near = [&](const Vec3& q) { return std::hypot(p[0] - q[0], p[2] - q[2]) < min_distance; };
    if (spaced && std::any_of(avoid.begin(), avoid.end(), [&](const ReachTarget& t) { return near(t.xyz); }))
      continue;
    if (spaced && std::any_of(out.begin(), out.end(), [&](const ReachTarget& t) { return near(t.xyz); }))
      continue;
    out.push_back({fmt::format("{}{:02}", prefix, out.size() + 1), p});
  }
  return out;
}

class EnvelopeJob {
 public:
  EnvelopeJob(ThrowJobArgs& a, const host::Endpoint& endpoint, bool as_json, std::ostream& out,
              std::ostream& err)
      : a_(a), endpoint_(endpoint), json_(as_json), out_(out), err_(err) {}

  ExitCode run() {
    if (a_.out.empty()) throw UsageError("--out: the envelope's directory");
    if (a_.throws < 3 || a_.throws > 10000)
      throw UsageError(fmt::format("--throws: {} is outside 3..10000", a_.throws));
    limits_ = limits_of(a_);
    file_.setup_palm = limits_.setup_palm;
    file_.envelope.plane_y = 0.0;
    load();
    fs::create_directories(fs::path(a_.out) / "runs");
    fs::create_directories(fs::path(a_.out) / "logs");
    throwing::PrimitiveFamily fam;
    fam.setup_deg = limits_.setup_deg;
    fam.soft_min_deg = limits_.soft_min_deg;
    fam.soft_max_deg = limits_.soft_max_deg;
    fam.max_velocity_deg_s = limits_.max_command;
    fam.release_share = 1.0;  // every throw of the sweep lets the ball go
    fam.release_delay_mean_s = limits_.release_delay.mean_s;
    const std::vector<throwing::Primitive> sweep = choose_sweep(fam);
    ExitCode rc = ExitCode::ok;
    if (static_cast<int>(file_.throws.size()) < a_.throws) {
      detail::SigintScope sigint;
      detail::Stack stack(stack_options(a_, endpoint_, err_, (fs::path(a_.out) / "logs").string()));
      stack.prepare();
      stack.open(a_.seed);
      detail::Runner runner(stack.endpoint());
      const auto t0 = std::chrono::steady_clock::now();
      const std::size_t before = file_.throws.size();
      for (int i = static_cast<int>(file_.throws.size()); i < a_.throws; ++i) {
        if (detail::interrupted()) {
          rc = ExitCode::interrupted;
          break;
        }
        throwing::EnvelopeThrow et =
            execute(stack, runner, sweep[static_cast<std::size_t>(i)], fmt::format("E{:03}", i + 1));
        file_.throws.push_back(std::move(et));
        save();
        const double per = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
                           static_cast<double>(file_.throws.size() - before);
        const auto& t = file_.throws.back();
        say(fmt::format("throw {}/{}: {}; ETA {:.0f} s", i + 1, a_.throws,
                        t.landed
                            ? fmt::format("landed at X {:.3f}, Z {:.3f} m ({:.3f} m ahead of the setup palm)",
                                          t.landing[0], t.landing[2], t.landing[2] - limits_.setup_palm[2])
                            : "no landing: " + last_problem_,
                        per * (a_.throws - i - 1)));
      }
      stack.stop();
    }
    save();
    write_svg();
    report();
    return rc;
  }

 private:
  std::string path() const { return (fs::path(a_.out) / "envelope.json").string(); }

  // The throws of the sweep. Without a model: the first --throws random primitives of the family. With one:
  // --candidates of them predicted through it, those whose palm stays inside the zone (with a margin: a throw
  // that leaves it is a fault, not a landing) kept, and --throws of those chosen by farthest-point sampling
  // of their predicted landings, starting from the farthest ahead, so the sweep spreads over the floor and
  // reaches its edges instead of piling up where random throws land most often.
  std::vector<throwing::Primitive> choose_sweep(const throwing::PrimitiveFamily& fam) {
    std::vector<throwing::Primitive> out;
    auto candidate = [&](int i) {
      return throwing::random_primitive(fam, a_.seed * 1000003ull + static_cast<std::uint64_t>(i));
    };
    if (a_.model.empty()) {
      for (int i = 0; i < a_.throws; ++i) out.push_back(candidate(i));
      return out;
    }
    planner::ModelFile mf;
    try {
      mf = planner::read_model_file(a_.model);
    } catch (const planner::PlanRefused& e) {
      throw InputError(std::string("--model ") + e.what());
    }
    std::unique_ptr<planner::ForwardModel> fm;
    try {
      fm = planner::ForwardModel::create(*mf.model, limits_.setup_palm);
    } catch (const std::invalid_argument& e) {
      throw InputError(fmt::format("--model {}: {}", a_.model, e.what()));
    }
    file_.model_fingerprint = fmt::format("{:016x}", model::fingerprint(*mf.model));
    const double lo = limits_.zone_y_min + a_.margin_m, hi = limits_.zone_y_max - a_.margin_m;
    std::vector<std::pair<throwing::Primitive, throwing::Vec2>> kept;
    for (int i = 0; i < a_.candidates; ++i) {
      throwing::Primitive p = candidate(i);
      const planner::RowMatrix Y = fm->predict(p.commands());
      bool inside = true;
      for (Eigen::Index k = 0; k < Y.rows() && inside; ++k) inside = Y(k, 1) >= lo && Y(k, 1) <= hi;
      if (!inside || p.hand_open_step < 0) continue;
      const double t = p.hand_open_step * kTickS + limits_.release_delay.mean_s;
      const throwing::PalmAt at = throwing::palm_at(Y, limits_.setup_palm, t, kTickS);
      const throwing::Landing l = throwing::land(at.p, at.v, file_.envelope.plane_y);
      if (!l.reaches) continue;
      kept.push_back({std::move(p), {l.point[0], l.point[2]}});
    }
    say(fmt::format("{} of {} random primitives stay inside the zone through the model", kept.size(),
                    a_.candidates));
    if (kept.empty())
      throw InputError("no candidate throw stays inside the zone through the model: more --candidates?");
    std::vector<double> nearest(kept.size(), std::numeric_limits<double>::infinity());
    std::size_t next = 0;
    for (std::size_t i = 1; i < kept.size(); ++i)
      if (kept[i].second[1] > kept[next].second[1]) next = i;
    const int random_throws = std::max(0, a_.throws - a_.directions);
    while (static_cast<int>(out.size()) < random_throws && out.size() < kept.size()) {
      out.push_back(kept[next].first);
      const throwing::Vec2 c = kept[next].second;
      std::size_t far = 0;
      for (std::size_t i = 0; i < kept.size(); ++i) {
        nearest[i] = std::min(nearest[i], std::hypot(kept[i].second[0] - c[0], kept[i].second[1] - c[1]));
        if (nearest[i] > nearest[far]) far = i;
      }
      next = far;
    }
    // The edge: a throw planned through the model at a target far beyond reach in each of --directions
    // directions around the setup palm (the planner gets as close as the speeds, the zone and the joint
    // limits let it: the farthest landing that way).
    std::vector<throwing::Primitive> directed;
    for (int d = 0; d < a_.directions; ++d) {
      const double angle = 2 * std::numbers::pi * d / a_.directions;
      const Vec3 far{limits_.setup_palm[0] + a_.reach_m * std::sin(angle), file_.envelope.plane_y,
                     limits_.setup_palm[2] + a_.reach_m * std::cos(angle)};
      planner::ThrowGuessOptions g;
      g.seed = a_.seed + static_cast<std::uint64_t>(d);
      planner::PrimitiveThrowOptions o =
          planner::primitive_throw_options(*fm, far, limits_, nullptr, nullptr, g);
      o.force = true;
      o.max_seconds = 20;
      const planner::PrimitiveThrowResult r = planner::plan_throw_primitive(*fm, o);
      say(fmt::format(
          "direction {}/{} ({:.0f} deg from ahead): the model lands it at X {:.3f}, Z {:.3f} m ({:.1f} s)",
          d + 1, a_.directions, angle * 180 / std::numbers::pi, r.predicted_landing[0],
          r.predicted_landing[2], r.solve.seconds));
      directed.push_back(r.primitive);
    }
    out.insert(out.begin(), directed.begin(), directed.end());
    if (static_cast<int>(out.size()) < a_.throws) a_.throws = static_cast<int>(out.size());
    return out;
  }

  void load() {
    if (!fs::exists(path())) return;
    if (!a_.resume) throw UsageError(path() + " exists: --resume continues its sweep, or give another --out");
    try {
      file_ = throwing::read_envelope(path());
    } catch (const std::invalid_argument& e) {
      // A sweep with fewer than 3 landings has no boundary yet: read its throws without one.
      std::ifstream in(path());
      std::stringstream ss;
      ss << in.rdbuf();
      const auto j = json::parse(ss.str(), nullptr, false);
      if (j.is_discarded() || !j.contains("throws")) throw InputError(e.what());
      for (const auto& t : j.at("throws")) {
        throwing::EnvelopeThrow et;
        et.id = t.value("id", std::string());
        et.primitive = throwing::primitive_from_json(t.at("primitive").dump());
        et.target = t.at("target").get<Vec3>();
        if (!t.at("landing").is_null()) et.landing = t.at("landing").get<Vec3>(), et.landed = true;
        file_.throws.push_back(std::move(et));
      }
    }
    if (file_.setup_palm != limits_.setup_palm)
      throw UsageError(
          fmt::format("--resume: {} was measured from another setup palm; give another --out", path()));
  }

  void hull() {
    std::vector<throwing::Vec2> pts;
    for (const auto& t : file_.throws)
      if (t.landed) pts.push_back({t.landing[0], t.landing[2]});
    file_.envelope.boundary = throwing::convex_hull(pts);
  }

  void save() {
    hull();
    write_file_atomic(path(), throwing::to_json(file_) + "\n");
  }

  throwing::EnvelopeThrow execute(detail::Stack& stack, detail::Runner& runner, throwing::Primitive prim,
                                  const std::string& id) {
    throwing::EnvelopeThrow et;
    et.id = id;
    const auto plan = throwing::bare_plan(prim, limits_.setup_palm);
    detail::PlanToRun p;
    p.plan_bytes = host::serialize_plan(*plan);
    p.steps = prim.steps();
    p.is_throw = true;
    const std::string dir = (fs::path(a_.out) / "runs" / id).string();
    fs::create_directories(dir);
    const std::string log_path = (fs::path(dir) / "can.log").string();
    detail::CanRecorder recorder(stack.can(), log_path);
    detail::RunOutcome o = runner.run(p, &recorder, detail::interrupted);
    recorder.stop();
    if (o.interrupted) throw detail::Interrupted();
    last_problem_.clear();
    et.primitive = prim;
    if (o.executed.outcome != "done") {
      last_problem_ = fmt::format(
          "{}{}{}", o.executed.outcome,
          o.executed.fault.empty() ? "" : " (" + o.executed.fault + ": " + o.executed.fault_reason + ")",
          o.executed.message.empty() ? "" : ": " + o.executed.message);
      return et;
    }
    const RunLog log = RunLog::read(log_path);
    const ThrowMeasurement m = measure_throw(log, o.step_ticks, plan->release_step, kThrowWaitTicks);
    if (!m.landing) {
      last_problem_ = "the ball did not land within the wait";
      return et;
    }
    const auto ticks = detail::complete_ticks(o.step_ticks);
    if (m.hand_open_tick && !ticks.empty())
      et.primitive.hand_open_step = static_cast<int>(*m.hand_open_tick - ticks.front());
    et.landing = *m.landing;
    et.target = *m.landing;
    et.landed = true;
    // The check by ballistics: the parabola from the measured release state against the BALL landing.
    if (m.palm_release_point && m.ball_release_velocity) {
      const auto b = throwing::land(*m.palm_release_point, *m.ball_release_velocity, file_.envelope.plane_y);
      ballistic_check_m_ =
          std::max(ballistic_check_m_, std::hypot(b.point[0] - et.landing[0], b.point[2] - et.landing[2]));
      ++ballistic_checked_;
    }
    return et;
  }

  std::vector<ReachTarget> marked_targets() const { return default_throw_targets(limits_.setup_palm); }

  void write_svg() const {
    View v;
    v.title = "the floor from above";
    v.x_label = "Z (m, forward)";
    v.y_label = "X (m)";
    for (const auto& p : file_.envelope.boundary) v.region.push_back({p[1], p[0]});
    v.region_label = fmt::format("envelope ({} landings)", landed());
    v.marks.push_back({"setup palm", "#7f7f7f", {limits_.setup_palm[2], limits_.setup_palm[0]}, 's'});
    bool first = true;
    for (const auto& t : file_.throws)
      if (t.landed) {
        v.marks.push_back({first ? "landings" : "", "#1f77b4", {t.landing[2], t.landing[0]}, 'o'});
        first = false;
      }
    for (const auto& t : marked_targets()) {
      const bool in = file_.envelope.boundary.size() >= 3 && file_.envelope.contains({t.xyz[0], t.xyz[2]});
      v.marks.push_back({"default target " + t.name + (in ? "" : " (outside)"),
                         in ? "#000000" : "#d62728",
                         {t.xyz[2], t.xyz[0]},
                         'x'});
    }
    const std::string svg = render_views(
        fmt::format("throwing envelope: {} of {} throws landed", landed(), file_.throws.size()), {v});
    write_file_atomic((fs::path(a_.out) / "envelope.svg").string(), svg);
  }

  int landed() const {
    return static_cast<int>(
        std::count_if(file_.throws.begin(), file_.throws.end(), [](const auto& t) { return t.landed; }));
  }

  void report() {
    json j;
    j["envelope"] = path();
    j["svg"] = (fs::path(a_.out) / "envelope.svg").string();
    j["throws"] = file_.throws.size();
    j["landed"] = landed();
    double zmin = 1e9, zmax = -1e9, xmin = 1e9, xmax = -1e9;
    for (const auto& p : file_.envelope.boundary)
      zmin = std::min(zmin, p[1]), zmax = std::max(zmax, p[1]), xmin = std::min(xmin, p[0]),
      xmax = std::max(xmax, p[0]);
    double area = 0;
    const auto& b = file_.envelope.boundary;
    for (std::size_t i = 0; i < b.size(); ++i) {
      const auto& p = b[i];
      const auto& q = b[(i + 1) % b.size()];
      area += p[0] * q[1] - q[0] * p[1];
    }
    j["boundary_points"] = b.size();
    j["area_m2"] = std::abs(area) / 2;
    if (b.size() >= 3) {
      j["ahead_m"] = {zmin - limits_.setup_palm[2], zmax - limits_.setup_palm[2]};
      j["x_m"] = {xmin, xmax};
    }
    j["ballistic_check_max_m"] = ballistic_checked_ ? json(ballistic_check_m_) : json(nullptr);
    j["targets"] = json::array();
    for (const auto& t : marked_targets()) {
      const bool have = b.size() >= 3;
      const double d = have ? file_.envelope.signed_distance({t.xyz[0], t.xyz[2]}) : 0.0;
      j["targets"].push_back({{"target", t.name},
                              {"xyz", t.xyz},
                              {"inside", have && d >= 0},
                              {"distance_to_edge_m", have ? json(d) : json(nullptr)}});
    }
    if (json_) {
      out_ << j.dump(2) << "\n";
      return;
    }
    out_ << fmt::format(
        "throw envelope: {} of {} throws landed; {} ({}), {}\n", landed(), file_.throws.size(), path(),
        b.size() >= 3 ? fmt::format("{} boundary points, {:.3f} m^2", b.size(), std::abs(area) / 2)
                      : "fewer than 3 landings: no region",
        j["svg"].get<std::string>());
    if (b.size() >= 3)
      out_ << fmt::format(
          "  reaches {:.3f} .. {:.3f} m ahead of the setup palm (Z {:.3f} .. {:.3f} m), X {:.3f} .. {:.3f} "
          "m\n",
          zmin - limits_.setup_palm[2], zmax - limits_.setup_palm[2], zmin, zmax, xmin, xmax);
    if (ballistic_checked_)
      out_ << fmt::format(
          "  ballistics from the measured release states agree with the BALL landings to {:.1f} mm (max of "
          "{})\n",
          ballistic_check_m_ * 1e3, ballistic_checked_);
    for (const auto& t : j["targets"])
      out_ << fmt::format(
          "  default target {}: {}\n", t["target"].get<std::string>(),
          t["distance_to_edge_m"].is_null()
              ? "–"
              : fmt::format("{} ({:.0f} mm {} the edge)", t["inside"].get<bool>() ? "inside" : "OUTSIDE",
                            std::abs(t["distance_to_edge_m"].get<double>()) * 1e3,
                            t["inside"].get<bool>() ? "inside" : "beyond"));
  }

  void say(const std::string& line) const {
    if (!a_.quiet) err_ << "throw envelope: " << line << "\n";
  }

  ThrowJobArgs& a_;
  const host::Endpoint& endpoint_;
  bool json_;
  std::ostream& out_;
  std::ostream& err_;
  planner::Limits limits_;
  throwing::EnvelopeFile file_;
  std::string last_problem_;
  double ballistic_check_m_ = 0;
  int ballistic_checked_ = 0;
};

// ---- the calibration
// -----------------------------------------------------------------------------------------
class CalibrateJob {
 public:
  CalibrateJob(ThrowJobArgs& a, const host::Endpoint& endpoint, bool as_json, std::ostream& out,
               std::ostream& err)
      : a_(a), endpoint_(endpoint), json_(as_json), out_(out), err_(err) {}

  ExitCode run() {
    if (a_.model.empty()) throw UsageError("--model: the model to calibrate");
    if (a_.out.empty()) throw UsageError("--out: the calibration's working directory (practice rounds)");
    if (a_.out_model.empty()) throw UsageError("--out-model: the calibrated model file to write");
    if (a_.practice < 1 || a_.practice > 1000)
      throw UsageError(fmt::format("--practice: {} is outside 1..1000", a_.practice));
    if (a_.rounds < 1 || a_.rounds > 20)
      throw UsageError(fmt::format("--rounds: {} is outside 1..20", a_.rounds));
    if (!a_.families_from.empty()) {  // checked before anything is written
      if (a_.family != "on")
        throw UsageError("--families-from: needs --family on (the families are what it reads)");
      (void)read_families(a_.families_from);
    }
    limits_ = limits_of(a_);
    planner::ModelFile mf;
    try {
      mf = planner::read_model_file(a_.model);
    } catch (const planner::PlanRefused& e) {
      throw InputError(std::string("--model ") + e.what());
    }
    // The release delay the planner weighs throws over: the model's measured one (an earlier calibration's)
    // or the configuration's until this calibration has measured its own (--release-delay measured), the
    // configuration's throughout (config).
    const planner::Limits configured = limits_;
    if (a_.release_delay == "measured") delay_ = mf.release_delay;
    limits_ = planner::with_release_delay(configured, delay_);
    envelope_ = envelope_of(a_, &mf);
    if (!a_.ahead.empty()) ahead_ = parse_range(a_.ahead, "--ahead");
    if (!a_.side.empty()) side_ = parse_range(a_.side, "--side");
    avoid_ = targets_to_avoid(a_, limits_.setup_palm);
    fs::create_directories(a_.out);
    std::string attachment = planner::attachment_with_envelope(mf.attachment, envelope_);
    // With families, each family learns its own calibration from the practice throws nearest its centre
    // (group g = its index); without, one calibration from them all (group 0).
    std::vector<throwing::ThrowFamily> families;
    if (a_.family == "on") families = make_families(*mf.model);
    const std::size_t groups = std::max<std::size_t>(1, families.size());
    std::vector<std::vector<throwing::PracticeThrow>> practice(groups);
    std::vector<std::optional<throwing::CalibrationChoice>> choices(groups);
    std::optional<throwing::Calibration> cal;  // without families: the one the next round throws with
    // Each practice throw's measured palm and the model's own (the plan's predicted palm less the path
    // residual it was planned with), per group: the path residual is learned from them, and the practice
    // throws' release states are taken from the model's path with it.
    std::vector<std::vector<PracticePath>> paths(groups);
    json rounds = json::array();
    for (int r = 0; r < a_.rounds; ++r) {
      std::vector<std::optional<throwing::PathResidual>> planned_with(groups);
      for (std::size_t g = 0; g < families.size(); ++g) planned_with[g] = families[g].path_residual;
      // The model this round throws with: the calibrations so far (none in the first round).
      const std::string round_model = (fs::path(a_.out) / fmt::format("round-{}.lncm", r + 1)).string();
      planner::write_model_file(round_model, *mf.model, attachment_of(attachment, families, cal, delay_));
      const auto targets = practice_targets(r);
      ExperimentArgs ea;
      ea.task = "throw";
      ea.models = {round_model};
      ea.out = calibrate_round_dir(a_.out, r + 1).string();
      ea.target_list = targets;
      ea.profile = a_.profile;
      ea.seed = a_.seed + static_cast<std::uint64_t>(r);
      ea.config = a_.config;
      ea.sim_path = a_.sim_path;
      ea.rt_path = a_.rt_path;
      ea.can = a_.can;
      ea.resume = a_.resume;
      ea.quiet = a_.quiet;
      say(fmt::format("round {}/{}: {} practice throws, {}", r + 1, a_.rounds, targets.size(),
                      calibrations_text(families, cal, r > 0)));
      std::ostringstream summary;
      const ExitCode rc = run_experiment(ea, endpoint_, false, summary, err_);
      if (rc != ExitCode::ok) {
        fmt::print(
            err_, "lancio: throw calibrate: round {} stopped ({}): {} keeps its throws; --resume continues\n",
            r + 1, host::exit_status(rc), ea.out);
        return rc;
      }
      const Results res = read_results((fs::path(ea.out) / "results.json").string());
      std::vector<double> errors;
      for (const auto& t : res.throws) {
        if (t.landing_error_m) errors.push_back(*t.landing_error_m);
        if (!t.landing || !t.model_release_point || !t.model_release_velocity || !t.model_landing ||
            !t.release_time_s)
          continue;
        // The family the throw was planned from (results.json; the nearest for results without it).
        const std::size_t g =
            families.empty() ? 0
            : t.family && *t.family >= 1 && static_cast<std::size_t>(*t.family) <= families.size()
                ? static_cast<std::size_t>(*t.family - 1)
                : static_cast<std::size_t>(throwing::nearest_family(families, t.target.xyz) -
                                           families.data());
        PracticePath pp;
        pp.round = r + 1;
        pp.path.measured = t.trajectory.actual;
        pp.path.model = t.trajectory.predicted;
        if (planned_with[g] && t.path_residual_throws > 0) {
          for (std::size_t i = 0; i < planned_with[g]->offset.size(); ++i) {
            const auto k = static_cast<std::size_t>(planned_with[g]->first_step) + i;
            if (k >= pp.path.model.size()) break;
            for (std::size_t a = 0; a < 3; ++a) pp.path.model[k][a] -= planned_with[g]->offset[i][a];
          }
        }
        pp.release_time_s = *t.release_time_s;
        pp.plane_y = t.target.xyz[1];
        pp.landing = *t.landing;
        paths[g].push_back(std::move(pp));
      }
      add_practice_trials(res, r);
      if (a_.release_delay == "measured") measure_delay(res, r, configured);
      // Each family's path residual from its practice throws so far, then every practice throw's model
      // release state with it (the calibration is fitted, and used, with the residual added).
      for (std::size_t g = 0; g < groups; ++g) {
        // Throws from a base the family no longer has (planned again after their round) leave its fits.
        if (!families.empty())
          std::erase_if(paths[g],
                        [&](const PracticePath& pp) { return pp.round <= families[g].planned_after_round; });
        std::optional<throwing::PathResidual> residual;
        if (!families.empty() && a_.path_residual == "on") {
          std::vector<const throwing::MeasuredPath*> measured;
          for (const auto& pp : paths[g]) measured.push_back(&pp.path);
          residual = throwing::mean_path_residual(
              measured, throwing::release_steps(families[g].base, families[g].hand_open_search,
                                                limits_.release_delay, kTickS));
          families[g].path_residual = residual;
        }
        practice[g].clear();
        for (const auto& pp : paths[g]) practice[g].push_back(practice_throw(pp, residual));
      }
      std::size_t total = 0;
      for (const auto& g : practice) total += g.size();
      if (total < 3)
        throw InputError(
            fmt::format("{} practice throws landed with a measured release: at least 3 are needed to fit "
                        "and check a calibration",
                        total));
      std::sort(errors.begin(), errors.end());
      const double median = errors.empty() ? NAN : errors[errors.size() / 2];
      json fits = json::array();
      for (std::size_t g = 0; g < groups; ++g) {
        const std::string who =
            families.empty() ? std::string() : fmt::format("family {}/{}: ", g + 1, families.size());
        std::optional<throwing::Calibration> kept;
        if (practice[g].size() < 3) {
          choices[g].reset();
          say(fmt::format("round {}/{}: {}{} practice throws, too few to fit a calibration (3)", r + 1,
                          a_.rounds, who, practice[g].size()));
          fits.push_back({{"family", families.empty() ? json(nullptr) : json(g + 1)},
                          {"calibration_throws", static_cast<int>(practice[g].size())},
                          {"chosen", "none"}});
        } else {
          auto& choice = choices[g];
          choice = throwing::choose_calibration(practice[g], a_.bandwidth_m, a_.lambda);
          choice->calibration.fitted_with = fmt::format(
              "lancio throw calibrate: {} practice throws{} in {} rounds, profile {}, seed {}; leave-one-out "
              "choice: {}",
              practice[g].size(),
              families.empty() ? "" : fmt::format(" of family {}/{}", g + 1, families.size()), r + 1,
              a_.profile, a_.seed, choice_text(*choice));
          if (choice->chosen != "none") kept = choice->calibration;
          say(fmt::format(
              "round {}/{}: {}{} practice throws: rms miss {:.0f} mm by the model alone{}; held out "
              "(leave one out): {}; keeping {}",
              r + 1, a_.rounds, who, practice[g].size(), choice->rms_model_m * 1e3,
              path_residual_throws(families, g) > 0
                  ? fmt::format(" with the path residual of {} throws", path_residual_throws(families, g))
                  : std::string(),
              choice_text(*choice),
              choice->chosen == "none" ? "no calibration" : "the " + choice->chosen + " calibration"));
          json loo = json::object();
          for (const auto& [name, rms] : choice->loo_rms_m) loo[name] = rms;
          fits.push_back({{"family", families.empty() ? json(nullptr) : json(g + 1)},
                          {"calibration_throws", static_cast<int>(practice[g].size())},
                          {"path_residual_throws", path_residual_throws(families, g)},
                          {"rms_model_m", choice->rms_model_m},
                          {"rms_corrected_m", choice->calibration.rms_after_m},
                          {"chosen", choice->chosen},
                          {"leave_one_out_rms_m", loo}});
        }
        if (families.empty())
          cal = kept;
        else
          families[g].calibration = kept;
      }
      // Bases planned over a delay the hand does not have are planned again for the next round (their
      // earlier throws leave the fits then; practice.lncd keeps them).
      const int replanned = r + 1 < a_.rounds ? replan_families(*mf.model, families, r, configured) : 0;
      say(fmt::format("round {}/{}: landing error median {:.0f} mm", r + 1, a_.rounds, median * 1e3));
      json round = {{"round", r + 1},
                    {"throws", targets.size()},
                    {"landed", errors.size()},
                    {"median_landing_error_m", errors.empty() ? json(nullptr) : json(median)},
                    {"calibration_throws", static_cast<int>(total)},
                    {"release_delay", delay_json(delay_)},
                    {"release_delay_measured", delay_json(measured_)},
                    {"families_replanned", replanned},
                    {"fits", fits},
                    {"results", (fs::path(ea.out) / "results.json").string()}};
      // The fields of a single calibration, as before families (scripts read them).
      if (families.empty()) {
        for (const char* k : {"rms_model_m", "rms_corrected_m", "chosen", "leave_one_out_rms_m"})
          if (fits[0].contains(k)) round[k] = fits[0][k];
      }
      rounds.push_back(round);
    }
    planner::write_model_file(a_.out_model, *mf.model, attachment_of(attachment, families, cal, delay_));
    const int landed_envelope = static_cast<int>(std::count_if(
        envelope_.throws.begin(), envelope_.throws.end(), [](const auto& t) { return t.landed; }));
    if (json_) {
      json j = {{"model", a_.out_model},
                {"rounds", rounds},
                {"release_delay", delay_json(delay_)},
                {"release_delay_measured", delay_json(measured_)},
                {"practice_data", (fs::path(a_.out) / "practice.lncd").string()},
                {"practice_data_trials", practice_trials_.size()}};
      if (families.empty()) {
        const auto& choice = choices[0];
        json c = choice ? json::parse(throwing::to_json(choice->calibration)) : json(nullptr);
        if (choice)
          c["throws"] = static_cast<int>(practice[0].size());  // fitted on (or, for "none", checked on)
        j["chosen"] = choice ? json(choice->chosen) : json("none");
        j["calibration"] = c;
      } else {
        j["families"] = json::array();
        for (std::size_t g = 0; g < families.size(); ++g) {
          const auto& choice = choices[g];
          j["families"].push_back(
              {{"family", g + 1},
               {"centre", families[g].centre},
               {"made_with", families[g].made_with},
               {"practice_throws", static_cast<int>(practice[g].size())},
               {"path_residual_throws", path_residual_throws(families, g)},
               {"rms_model_m", choice ? json(choice->rms_model_m) : json(nullptr)},
               {"chosen", choice ? json(choice->chosen) : json("none")},
               {"rms_held_out_m", choice ? json(choice->calibration.rms_after_m) : json(nullptr)}});
        }
      }
      out_ << j.dump(2) << "\n";
    } else if (families.empty()) {
      const auto& choice = choices[0];
      out_ << fmt::format(
          "throw calibrate: wrote {} ({} of {} practice throws: rms miss {:.0f} mm by the model alone, "
          "{:.0f} mm held out; the envelope of {} landings)\n",
          a_.out_model,
          !choice || choice->chosen == "none" ? std::string("no calibration: none beat the model alone on")
                                              : "the " + choice->chosen + " calibration",
          practice[0].size(), choice ? choice->rms_model_m * 1e3 : NAN,
          choice ? choice->calibration.rms_after_m * 1e3 : NAN, landed_envelope);
    } else {
      out_ << fmt::format(
          "throw calibrate: wrote {} ({} throw families; the envelope of {} landings) and {} ({} practice "
          "throws as a dataset)\n",
          a_.out_model, families.size(), landed_envelope, (fs::path(a_.out) / "practice.lncd").string(),
          practice_trials_.size());
      for (std::size_t g = 0; g < families.size(); ++g) {
        const auto& choice = choices[g];
        out_ << fmt::format(
            "  family {} at X {:.3f}, Z {:.3f}: {} practice throws, {}{}\n", g + 1, families[g].centre[0],
            families[g].centre[2], practice[g].size(),
            path_residual_throws(families, g) > 0
                ? fmt::format("the path residual of {} throws, ", path_residual_throws(families, g))
                : std::string(),
            !choice ? std::string("no calibration (too few)")
            : choice->chosen == "none"
                ? fmt::format("no calibration (none beat the model alone's {:.0f} mm)",
                              choice->rms_model_m * 1e3)
                : fmt::format("the {} calibration: rms miss {:.0f} mm by the model alone, {:.0f} mm held out",
                              choice->chosen, choice->rms_model_m * 1e3,
                              choice->calibration.rms_after_m * 1e3));
      }
    }
    if (!json_) {
      std::string text;
      (void)planner::with_release_delay(limits_, delay_, &text);
      out_ << fmt::format("  the release delay {}\n", text);
    }
    return ExitCode::ok;
  }

 private:
  static std::string choice_text(const throwing::CalibrationChoice& c) {
    std::string s;
    for (const auto& [name, rms] : c.loo_rms_m)
      s += fmt::format("{}{} {:.0f} mm", s.empty() ? "" : ", ", name, rms * 1e3);
    return s;
  }

  // Every practice throw that ran to the end, as a trial of OUT/practice.lncd: its commands and the measured
  // palm at the start of each step (the setup palm, then TRUTH at the end of the step before). A forward
  // model can be refined on them (lancio train narx --init, with the babbling), where the throws it plans go:
  // the babbling has few samples at throwing speed. The joints are the commanded posture (the setup posture
  // plus the command integral): results.json keeps no encoder readings. Written after every round.
  void add_practice_trials(const Results& res, int round) {
    for (const auto& t : res.throws) {
      if (t.executed.outcome != "done" || t.planned.plan_file.empty()) continue;
      auto p = std::make_unique<plan::Plan>();
      plan::PlanError e;
      std::vector<std::uint8_t> bytes;
      try {
        bytes = host::read_file(t.planned.plan_file);
      } catch (const std::exception&) {
        continue;  // a plan file moved away: that throw is not in the dataset
      }
      if (!plan::parse(bytes, *p, e)) continue;
      const std::size_t K = p->steps;
      if (t.trajectory.actual.size() < K ||
          std::any_of(t.trajectory.actual.begin(),
                      t.trajectory.actual.begin() + static_cast<std::ptrdiff_t>(K),
                      [](const auto& a) { return !a.has_value(); }))
        continue;
      dataset::Trial trial;
      trial.meta.index = static_cast<std::uint32_t>(practice_trials_.size());
      trial.meta.seed = static_cast<std::uint64_t>(round + 1);
      trial.steps.resize(K);
      auto q = limits_.setup_deg;
      for (std::size_t k = 0; k < K; ++k) {
        auto& s = trial.steps[k];
        for (std::size_t j = 0; j < 7; ++j) s.command[j] = p->commands[k][j];
        s.joints = q;
        s.palm = k == 0 ? limits_.setup_palm : *t.trajectory.actual[k - 1];
        for (std::size_t j = 0; j < 7; ++j) q[j] += p->commands[k][j] * kTickS;
      }
      practice_trials_.push_back(std::move(trial));
    }
    dataset::DatasetInfo info;
    info.dt_us = static_cast<std::uint32_t>(std::lround(kTickS * 1e6));
    info.description = json{{"source", "lancio throw calibrate"},
                            {"regime", "practice throws"},
                            {"profile", a_.profile},
                            {"seed", a_.seed},
                            {"rounds", round + 1},
                            {"palm", "TRUTH at the end of the step before (the setup palm at step 0)"},
                            {"joints", "commanded: the setup posture plus the command integral"}}
                           .dump();
    const fs::path path = fs::path(a_.out) / "practice.lncd";
    const fs::path tmp = fs::path(a_.out) / "practice.lncd.tmp";
    dataset::write_dataset(tmp, info, practice_trials_);
    fs::rename(tmp, path);
  }
  std::vector<dataset::Trial> practice_trials_;
  std::vector<double> delays_;  // every practice throw's measured release delay, s
  std::optional<throwing::MeasuredReleaseDelay> measured_;  // the practice throws so far (10 or more)
  std::optional<throwing::MeasuredReleaseDelay> delay_;  // what the planner weighs throws over (none: config)

  static int path_residual_throws(const std::vector<throwing::ThrowFamily>& families, std::size_t g) {
    return g < families.size() && families[g].path_residual ? families[g].path_residual->throws : 0;
  }
  struct PracticePath {
    int round = 0;                // 1-based
    throwing::MeasuredPath path;  // the model's palm alone (less the residual the throw was planned with)
    double release_time_s = 0, plane_y = 0;
    Vec3 landing{};
  };
  // A practice throw for the calibration: the model's palm (with the residual) at the measured release.
  throwing::PracticeThrow practice_throw(const PracticePath& pp,
                                         const std::optional<throwing::PathResidual>& residual) const {
    const std::vector<Vec3>& model = pp.path.model;
    throwing::RowMatrix Y(static_cast<Eigen::Index>(model.size()), 3);
    for (std::size_t k = 0; k < model.size(); ++k)
      for (std::size_t a = 0; a < 3; ++a)
        Y(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(a)) = model[k][a];
    if (residual) residual->add_to(Y);
    const throwing::PalmAt at = throwing::palm_at(Y, limits_.setup_palm, pp.release_time_s, kTickS);
    throwing::PracticeThrow p;
    p.release_p = at.p;
    p.release_v = at.v;
    p.predicted_landing = throwing::land(at.p, at.v, pp.plane_y).point;
    p.landing = pp.landing;
    return p;
  }

  static std::string attachment_of(const std::string& attachment,
                                   const std::vector<throwing::ThrowFamily>& families,
                                   const std::optional<throwing::Calibration>& cal,
                                   const std::optional<throwing::MeasuredReleaseDelay>& delay) {
    const std::string with = planner::attachment_with_release_delay(attachment, delay);
    if (!families.empty()) return planner::attachment_with_families(with, families);
    return cal ? planner::attachment_with_calibration(with, *cal) : with;
  }
  // The release delays of every practice throw so far (results.json's release_delay_s, measured from the
  // ball's flight), and from kMinReleaseDelayThrows of them on, the distribution the next rounds and the
  // calibrated model plan with. A delay outside (0, 2] s is not one (a release misread) and is left out.
  void measure_delay(const Results& res, int round, const planner::Limits& configured) {
    int dropped = 0;
    for (const auto& t : res.throws) {
      if (!t.release_delay_s) continue;
      if (throwing::plausible_release_delay(*t.release_delay_s))
        delays_.push_back(*t.release_delay_s);
      else
        ++dropped;
    }
    if (dropped > 0)
      say(
          fmt::format("round {}/{}: {} practice throws' release delays are not delays (outside (0, 2] s): "
                      "left out of the measured distribution",
                      round + 1, a_.rounds, dropped));
    auto m = throwing::measure_release_delay(delays_);
    if (!m) {
      say(fmt::format("round {}/{}: {} release delays measured, fewer than {}: the next round plans with {}",
                      round + 1, a_.rounds, delays_.size(), throwing::kMinReleaseDelayThrows,
                      delay_ ? "the model's measured delay" : "the configuration's"));
      return;
    }
    m->fitted_with =
        fmt::format("lancio throw calibrate: {} practice throws in {} rounds, profile {}, seed {}", m->throws,
                    round + 1, a_.profile, a_.seed);
    measured_ = m;
    // A measurement within its sampling error of the configuration's confirms it: the configuration's is
    // kept (a sample's estimate is noisier than the hand's documented figures). One that differs replaces it.
    const bool differs = throwing::differs(*m, configured.release_delay);
    delay_ = differs ? m : std::nullopt;
    std::string text;
    limits_ = planner::with_release_delay(configured, delay_, &text);
    say(fmt::format("round {}/{}: the release delay measured on {} practice throws: {}; {}", round + 1,
                    a_.rounds, m->throws, throwing::describe(m->delay),
                    differs ? "it differs from the configuration's (" +
                                  throwing::describe(configured.release_delay) +
                                  "), so the next rounds and the model plan with it"
                            : "it agrees with the configuration's, which is kept"));
  }
  static json delay_json(const std::optional<throwing::MeasuredReleaseDelay>& d) {
    return d ? json::parse(throwing::to_json(*d)) : json(nullptr);
  }
  static std::string calibrations_text(const std::vector<throwing::ThrowFamily>& families,
                                       const std::optional<throwing::Calibration>& cal, bool fitted) {
    if (families.empty())
      return cal      ? fmt::format("with the calibration of {} throws", cal->throws)
             : fitted ? "no calibration (none beat the model alone)"
                      : "no calibration yet";
    const auto n = std::count_if(families.begin(), families.end(),
                                 [](const throwing::ThrowFamily& f) { return f.calibration.has_value(); });
    return fmt::format("{} throw families, {} of them calibrated", families.size(), n);
  }

  static std::vector<throwing::ThrowFamily> read_families(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw InputError(fmt::format("{}: cannot be read", path));
    std::stringstream ss;
    ss << in.rdbuf();
    std::vector<throwing::ThrowFamily> out;
    try {
      for (const auto& f : json::parse(ss.str())) out.push_back(throwing::family_from_json(f.dump()));
    } catch (const std::exception& e) {
      throw InputError(fmt::format("{}: {}", path, e.what()));
    }
    if (out.empty()) throw InputError(path + ": no family");
    return out;
  }

  // The throw families the practice throws are planned from (throwing::ThrowFamily): --families K centres
  // spread over the practice region by k-means of 400 points drawn as the practice targets are (each centre
  // a mean of points of the region, which is convex: inside it), each family's base planned freely (from the
  // envelope's nearest throw) for its centre. Kept in OUT/families.json, so --resume plans from the same
  // bases; --families-from copies an earlier calibration's there.
  std::vector<throwing::ThrowFamily> make_families(const model::Model& m) const {
    const std::string path = (fs::path(a_.out) / "families.json").string();
    if (fs::exists(path)) {
      if (!a_.resume)
        throw UsageError(path + " exists: --resume continues the calibration, or give another --out");
      return read_families(path);
    }
    if (!a_.families_from.empty()) {
      // Read (and so checked) before it is copied: a file that is not families changes nothing.
      std::vector<throwing::ThrowFamily> from = read_families(a_.families_from);
      // Their bases as they are; which rounds of the earlier calibration threw an older base is its own.
      for (auto& f : from) f.planned_after_round = 0;
      write_families(from);
      return from;
    }

    const std::vector<ReachTarget> spread = region_points(400, 0x63656e74ull, false);
    // Auto: one family per 0.08 m^2 of the region (at most 8; measured: a family's plans reach about 0.2 m
    // from its centre before the model's misses grow). The region's area: its bounding box's, times the
    // share of the box's random points region_points kept.
    const double area = region_area();
    const int count = std::min<int>(
        static_cast<int>(spread.size()),
        a_.families > 0 ? a_.families : std::clamp(static_cast<int>(std::lround(area / 0.08)), 1, 8));
    const std::vector<Vec3> centres = kmeans(spread, count);
    auto fm = planner::ForwardModel::create(m, limits_.setup_palm);
    std::vector<throwing::ThrowFamily> out;
    for (std::size_t i = 0; i < centres.size(); ++i)
      out.push_back(plan_family(*fm, centres[i], i, centres.size()));
    write_families(out);
    return out;
  }

  // Family i of n: its base planned for centre c over the release delay the calibration plans with now, with
  // a landing calibration when one is given (what an earlier base's practice throws taught about where the
  // model's landings fall in this region).
  throwing::ThrowFamily plan_family(planner::ForwardModel& fm, const Vec3& c, std::size_t i, std::size_t n,
                                    const throwing::Calibration* calibration = nullptr) const {
    throwing::ThrowFamily f;
    f.regularisation = a_.family_regularisation;
    f.runup = a_.family_runup == "on";
    f.hand_open_search = a_.family_hand_open_search;
    f.joints = planner::parse_joint_list(a_.family_joints, "--family-joints");
    f.base_release_delay = limits_.release_delay;
    planner::ThrowGuessOptions g;
    g.seed = a_.seed;
    std::string source;
    planner::PrimitiveThrowOptions o =
        planner::primitive_throw_options(fm, c, limits_, &envelope_, calibration, g, &source);
    // The base is planned from each of the kGuesses envelope throws that landed nearest the centre; the
    // one the model expects to miss least is kept (a base is planned once and every throw of its family
    // starts from it: worth the few seconds). It moves the family's joints only (from the guess's), the
    // others at rest; the hand-open step is searched here and kept by the family.
    constexpr std::size_t kGuesses = 4;
    std::vector<const throwing::EnvelopeThrow*> guesses;
    for (const auto& t : envelope_.throws)
      if (t.landed) guesses.push_back(&t);
    auto dist = [&](const throwing::EnvelopeThrow* t) {
      return std::hypot(t->landing[0] - c[0], t->landing[2] - c[2]);
    };
    std::sort(guesses.begin(), guesses.end(), [&](auto* a, auto* b) { return dist(a) < dist(b); });
    if (guesses.size() > kGuesses) guesses.resize(kGuesses);
    const std::size_t shapes = static_cast<std::size_t>(o.initial.shapes());
    std::optional<planner::PrimitiveThrowResult> r;
    std::string from = source;
    for (std::size_t k = 0; k < std::max<std::size_t>(1, guesses.size()); ++k) {
      if (!guesses.empty()) {
        o.initial = guesses[k]->primitive;
        while (static_cast<std::size_t>(o.initial.shapes()) < shapes) o.initial.burst.push_back({});
      }
      for (std::size_t j = 0; j < 7; ++j)
        if (!f.joints[j]) {
          o.initial.runup_deg[j] = 0;
          for (auto& b : o.initial.burst) b[j] = 0;
        }
      o.joints = f.joints;
      o.limits.zone_margin_m = std::max(limits_.zone_margin_m, f.zone_margin_m);
      o.force = true;
      planner::PrimitiveThrowResult one = planner::plan_throw_primitive(fm, o);
      if (!r || one.expected_miss_m < r->expected_miss_m) {
        r = std::move(one);
        if (!guesses.empty())
          from = fmt::format("the envelope's throw {} (landed {:.0f} mm from it; the best of {} nearest)",
                             guesses[k]->id, dist(guesses[k]) * 1e3, guesses.size());
      }
    }
    f.base = r->primitive;
    f.centre = c;
    f.made_with = fmt::format(
        "lancio throw calibrate: family {} of {}, planned for ({:.3f}, {:.3f}, {:.3f}) from {} over the "
        "release delay {}; the model predicts a miss of {:.0f} mm",
        i + 1, n, c[0], c[1], c[2], from, throwing::describe(limits_.release_delay),
        r->expected_miss_m * 1e3);
    say(f.made_with);
    return f;
  }

  void write_families(const std::vector<throwing::ThrowFamily>& families) const {
    json all = json::array();
    for (const auto& f : families) all.push_back(json::parse(throwing::to_json(f)));
    write_file_atomic((fs::path(a_.out) / "families.json").string(), all.dump(2) + "\n");
  }

  // After the release delay is measured: the bases planned over a delay it differs from (throwing::differs;
  // a base without a recorded one: the configuration's) are planned again over it, from the same centres,
  // before the next round. A base planned for a 25 ms spread that the hand does not have trades its aim for
  // it (on ideal, the far families' bases fell short). Bases from --families-from are the user's, kept.
  // Returns how many were planned again.
  int replan_families(const model::Model& m, std::vector<throwing::ThrowFamily>& families, int round,
                      const planner::Limits& configured) const {
    int replanned = 0;
    if (!delay_ || !a_.families_from.empty() || families.empty()) return replanned;
    std::unique_ptr<planner::ForwardModel> fm;
    for (std::size_t g = 0; g < families.size(); ++g) {
      const throwing::ReleaseDelay planned =
          families[g].base_release_delay.value_or(configured.release_delay);
      if (!throwing::differs(*delay_, planned)) continue;
      if (!fm) fm = planner::ForwardModel::create(m, limits_.setup_palm);
      // Aimed with the old base's calibration: the landing basis is a function of the predicted landing, so
      // it carries the model's error in this region to the new base.
      const throwing::Calibration* cal = families[g].calibration ? &*families[g].calibration : nullptr;
      throwing::ThrowFamily f = plan_family(*fm, families[g].centre, g, families.size(), cal);
      f.made_with += fmt::format(" (planned again after round {}: the measured delay differs from {})",
                                 round + 1, throwing::describe(planned));
      f.planned_after_round = round + 1;
      families[g] = std::move(f);  // no calibration, no path residual: those were the old base's
      ++replanned;
    }
    if (replanned == 0) return replanned;
    write_families(families);
    say(
        fmt::format("round {}/{}: {} of {} family bases planned again over the measured release delay; their "
                    "earlier practice throws leave their fits",
                    round + 1, a_.rounds, replanned, families.size()));
    return replanned;
  }

  // k centres of the points (X, Z) by Lloyd's k-means, started from the farthest-point spread (the first
  // the point farthest from the mean): deterministic.
  static std::vector<Vec3> kmeans(const std::vector<ReachTarget>& pts, int k) {
    auto d2 = [](const Vec3& a, const Vec3& b) {
      return (a[0] - b[0]) * (a[0] - b[0]) + (a[2] - b[2]) * (a[2] - b[2]);
    };
    Vec3 mean{0, pts.front().xyz[1], 0};
    for (const auto& p : pts)
      mean[0] += p.xyz[0] / static_cast<double>(pts.size()),
          mean[2] += p.xyz[2] / static_cast<double>(pts.size());
    std::vector<Vec3> c;
    if (k == 1) return {mean};
    std::vector<double> nearest(pts.size(), std::numeric_limits<double>::infinity());
    Vec3 from = mean;
    for (int i = 0; i < k; ++i) {
      std::size_t far = 0;
      double best = -1;
      for (std::size_t j = 0; j < pts.size(); ++j) {
        nearest[j] = std::min(nearest[j], d2(pts[j].xyz, from));
        if (nearest[j] > best) best = nearest[j], far = j;
      }
      if (i == 0) std::fill(nearest.begin(), nearest.end(), std::numeric_limits<double>::infinity());
      from = pts[far].xyz;
      c.push_back(from);
    }
    for (int iter = 0; iter < 50; ++iter) {
      std::vector<Vec3> sum(c.size(), Vec3{0, mean[1], 0});
      std::vector<int> count(c.size(), 0);
      for (const auto& p : pts) {
        std::size_t best = 0;
        for (std::size_t i = 1; i < c.size(); ++i)
          if (d2(p.xyz, c[i]) < d2(p.xyz, c[best])) best = i;
        sum[best][0] += p.xyz[0], sum[best][2] += p.xyz[2], ++count[best];
      }
      for (std::size_t i = 0; i < c.size(); ++i)
        if (count[i] > 0) c[i] = {sum[i][0] / count[i], mean[1], sum[i][2] / count[i]};
    }
    return c;
  }

  // Round r's targets: uniform inside the envelope at least margin inside its edge (and in --ahead), at least
  // --min-distance from every target to avoid and from each other.
  std::vector<ReachTarget> practice_targets(int round) const {
    std::vector<ReachTarget> out = region_points(
        a_.practice, static_cast<std::uint64_t>(round) + 0x70726163ull, true, fmt::format("P{}-", round + 1));
    if (out.empty())
      throw UsageError(
          "no practice target fits inside the envelope (with --margin, --ahead, --side and --min-distance)");
    return out;
  }
  // The practice region's area (m^2): the share of 4000 uniform points of its bounding box that fall inside
  // the envelope (at least --margin inside its edge), times the box's area.
  double region_area() const {
    const auto [xl, xh, zl, zh] = region_box();
    std::uint64_t state = mix(0x61726561ull);
    int in = 0;
    constexpr int kPoints = 4000;
    for (int i = 0; i < kPoints; ++i) {
      const double x = xl + (xh - xl) * uniform(state), z = zl + (zh - zl) * uniform(state);
      if (envelope_.envelope.signed_distance({x, z}) >= a_.margin_m) ++in;
    }
    return (xh > xl && zh > zl) ? (xh - xl) * (zh - zl) * in / kPoints : 0.0;
  }
  std::array<double, 4> region_box() const {
    return experiment::region_box(envelope_, limits_.setup_palm, ahead_, side_);
  }
  // Up to n points uniform inside the envelope at least --margin inside its edge and in --ahead / --side;
  // spaced: at least --min-distance from every target to avoid and from each other.
  std::vector<ReachTarget> region_points(int n, std::uint64_t salt, bool spaced,
                                         const std::string& prefix = "C") const {
    std::vector<ReachTarget> out = draw_region_points(envelope_, region_box(), a_.margin_m, a_.min_distance_m,
                                                      avoid_, n, a_.seed * 7919u + salt, spaced, prefix);
    if (out.empty())
      throw UsageError(
          "no point of the practice region lies inside the envelope (with --margin, --ahead and --side)");
    return out;
  }

  void say(const std::string& line) const {
    if (!a_.quiet) err_ << "throw calibrate: " << line << "\n";
  }

  ThrowJobArgs& a_;
  const host::Endpoint& endpoint_;
  bool json_;
  std::ostream& out_;
  std::ostream& err_;
  planner::Limits limits_;
  throwing::EnvelopeFile envelope_;
  std::optional<std::pair<double, double>> ahead_, side_;
  std::vector<ReachTarget> avoid_;
};

// `lancio throw targets`: held-out targets for judging a calibration, drawn as the practice targets are
// (uniform inside the envelope, --margin inside its edge, in --ahead / --side) but never within
// --min-distance of a practice target of the --practice directories, of the default throw targets, of
// --avoid's, or of each other. Writes them as a --targets CSV (name,x,y,z). Needs no stack.
class TargetsJob {
 public:
  TargetsJob(ThrowJobArgs& a, bool as_json, std::ostream& out) : a_(a), json_(as_json), out_(out) {}

  ExitCode run() {
    const planner::Limits limits = limits_of(a_);
    std::optional<planner::ModelFile> mf;
    if (a_.envelope.empty()) {
      if (a_.model.empty()) throw UsageError("give --envelope envelope.json or --model M (holding one)");
      try {
        mf = planner::read_model_file(a_.model);
      } catch (const planner::PlanRefused& e) {
        throw InputError(std::string("--model ") + e.what());
      }
    }
    const throwing::EnvelopeFile envelope = envelope_of(a_, mf ? &*mf : nullptr);
    std::optional<std::pair<double, double>> ahead, side;
    if (!a_.ahead.empty()) ahead = parse_range(a_.ahead, "--ahead");
    if (!a_.side.empty()) side = parse_range(a_.side, "--side");
    std::vector<ReachTarget> avoid = targets_to_avoid(a_, limits.setup_palm);
    std::size_t practice = 0;
    for (const auto& dir : a_.practice_dirs) {
      std::size_t found = 0;
      for (int r = 1; fs::exists(calibrate_round_dir(dir, r) / "results.json"); ++r)
        for (const auto& t : read_results((calibrate_round_dir(dir, r) / "results.json").string()).throws)
          avoid.push_back(t.target), ++found;
      if (found == 0)
        throw InputError("--practice " + dir +
                         ": no round-N/results.json with practice targets (the --out of "
                         "`lancio throw calibrate`)");
      practice += found;
    }
    std::vector<ReachTarget> targets =
        draw_region_points(envelope, region_box(envelope, limits.setup_palm, ahead, side), a_.margin_m,
                           a_.min_distance_m, avoid, a_.count, a_.seed * 7919u + 0x74657374ull, true, "U");
    if (static_cast<int>(targets.size()) < a_.count)
      throw InputError(fmt::format(
          "only {} of {} targets fit inside the envelope {} m inside its edge{}{} and {} m from the {} "
          "targets "
          "to avoid ({} practice targets) and from each other: fewer --count, a smaller --min-distance or "
          "--margin, or a wider --ahead / --side",
          targets.size(), a_.count, a_.margin_m, ahead ? " and --ahead" : "", side ? " and --side" : "",
          a_.min_distance_m, avoid.size(), practice));
    // The CSV's precision (0.1 mm) in --json too, so both say the same targets.
    for (auto& t : targets)
      for (double& x : t.xyz) x = std::round(x * 1e4) / 1e4;
    std::string csv = "name,x,y,z\n";
    for (const auto& t : targets)
      csv += fmt::format("{},{:.4f},{:.4f},{:.4f}\n", t.name, t.xyz[0], t.xyz[1], t.xyz[2]);
    write_file_atomic(a_.out, csv);
    if (json_) {
      json j = {{"out", a_.out}, {"seed", a_.seed}, {"avoided_practice_targets", practice}};
      j["targets"] = json::array();
      for (const auto& t : targets) j["targets"].push_back({{"name", t.name}, {"xyz", t.xyz}});
      out_ << j.dump(2) << "\n";
    } else {
      fmt::print(out_,
                 "{} targets -> {} (at least {} m from {} practice targets and the {} others to avoid)\n",
                 targets.size(), a_.out, a_.min_distance_m, practice, avoid.size() - practice);
    }
    return ExitCode::ok;
  }

 private:
  ThrowJobArgs& a_;
  bool json_;
  std::ostream& out_;
};

void add_stack_options(CLI::App* c, ThrowJobArgs& a) {
  c->add_option("--out", a.out, "the job's directory (created)")->required();
  c->add_option("--profile", a.profile,
                "lancio-sim's profile when the job starts it: ideal | icub (default ideal)")
      ->check(CLI::IsMember({"ideal", "icub"}));
  c->add_option("--seed", a.seed, "seed of the throws (and lancio-sim's; default 1)");
  c->add_option("--config", a.config, "lancio-rt's TOML configuration (speeds, zone, joint limits, hand)");
  c->add_option("--sim", a.sim_path,
                "lancio-sim binary (default: beside lancio, in its build tree, or on $PATH)");
  c->add_option("--rt", a.rt_path,
                "lancio-rt binary (default: beside lancio, in its build tree, or on $PATH)");
  c->add_option("--can", a.can, "CAN interface (default $LANCIO_CAN, else vcan0)")
      ->envname("LANCIO_CAN")
      ->default_val("vcan0");
  c->add_flag("--resume", a.resume, "continue the job in --out");
  c->add_flag("--quiet", a.quiet, "no progress on stderr");
}

ExitCode exit_code_of(const std::exception& e) {
  if (dynamic_cast<const UsageError*>(&e) || dynamic_cast<const std::invalid_argument*>(&e))
    return ExitCode::usage;
  if (dynamic_cast<const StackError*>(&e) || dynamic_cast<const host::ConnectError*>(&e) ||
      dynamic_cast<const host::ProtocolError*>(&e))
    return ExitCode::cannot_connect;
  if (dynamic_cast<const detail::Interrupted*>(&e)) return ExitCode::interrupted;
  return ExitCode::refused;
}

}  // namespace

CLI::App* add_throw_jobs(host::Commands& commands, ThrowJobArgs& a) {
  auto* t = commands.group(commands.root(), "throw",
                           "the throwing envelope and the landing calibration, measured on lancio-rt");
  const host::Commands::Run run = [&a](const host::Context& c) {
    return run_throw_job(a, c.endpoint(), c.json, c.out, c.err);
  };
  a.envelope_cmd = commands.add(
      *t, "envelope",
      "sweep random throw primitives on the stack, record their landings: envelope.json, envelope.svg", run);
  add_stack_options(a.envelope_cmd, a);
  a.envelope_cmd->add_option("--throws", a.throws, "throws in the sweep (default 48)");
  a.envelope_cmd->add_option(
      "--model", a.model,
      "screen the sweep through this model (LNCM): keep throws it predicts inside the zone, "
      "spread them over their predicted landings (default: plain random primitives)");
  a.envelope_cmd->add_option("--candidates", a.candidates,
                             "random primitives screened with --model (default 1500)");
  a.envelope_cmd
      ->add_option(
          "--directions", a.directions,
          "--model: of the throws, this many planned towards the edge, one per direction (default 12)")
      ->check(CLI::NonNegativeNumber);
  a.envelope_cmd
      ->add_option("--reach", a.reach_m,
                   "--model: the directed throws aim this far from the setup palm, m (default 1.5)")
      ->check(CLI::PositiveNumber);
  a.envelope_cmd
      ->add_option("--margin", a.margin_m,
                   "--model: the predicted palm this far inside the zone, m (default 0.03)")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd = commands.add(
      *t, "calibrate",
      "practice throws inside the envelope, fit the landing calibration, write the calibrated model", run);
  add_stack_options(a.calibrate_cmd, a);
  a.calibrate_cmd->add_option("--model", a.model, "the model to calibrate (LNCM)")->required();
  a.calibrate_cmd->add_option("--out-model", a.out_model, "the calibrated model to write (LNCM)")->required();
  a.calibrate_cmd->add_option("--envelope", a.envelope, "envelope.json (default: the one the model holds)");
  a.calibrate_cmd->add_option("--practice", a.practice, "practice throws per round (default 12)");
  a.calibrate_cmd->add_option("--rounds", a.rounds, "rounds (default 2; each refits on every throw so far)");
  a.calibrate_cmd->add_option(
      "--avoid", a.avoid_file,
      "CSV name,x,y,z of targets the practice must not use (the default throw targets always)");
  a.calibrate_cmd
      ->add_option("--min-distance", a.min_distance_m,
                   "practice targets at least this far from those and from each other, m (default 0.05)")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd
      ->add_option("--margin", a.margin_m,
                   "practice targets this far inside the envelope's edge, m (default 0.03)")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd->add_option(
      "--ahead", a.ahead,
      "MIN,MAX: practice only this far ahead (Z) of the setup palm, m (default: all the envelope)");
  a.calibrate_cmd->add_option("--lambda", a.lambda, "ridge weight of the fit (default 1e-3)")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd
      ->add_option("--bandwidth", a.bandwidth_m,
                   "refit the calibration around each target, practice throws weighted by their landing's "
                   "distance to it with this scale, m (default 0.15; 0: no local candidate). The "
                   "calibration kept is the candidate (none, offset, linear, local) with the smallest "
                   "leave-one-out miss on the practice throws")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd
      ->add_option(
          "--family", a.family,
          "on: spread throw families over the practice region, plan a base throw for each, and plan every "
          "throw near its nearest family's base (stored in the model: neighbouring targets get "
          "neighbouring plans, whose misses a calibration can learn; one calibration per family); off: "
          "plan each throw freely, one calibration (default on)")
      ->check(CLI::IsMember({"on", "off"}));
  a.calibrate_cmd
      ->add_option("--families", a.families,
                   "--family on: how many throw families share the practice region, each with its own base "
                   "and calibration (default 0: one per 0.08 m^2 of the region, at most 8)")
      ->check(CLI::Range(0, 20));
  a.calibrate_cmd
      ->add_option("--family-runup", a.family_runup,
                   "on: a family's throws plan the run-up posture of its joints too, near the base's; off: "
                   "the base's (default on)")
      ->check(CLI::IsMember({"on", "off"}));
  a.calibrate_cmd->add_option(
      "--family-joints", a.family_joints,
      "the joints a family's throws plan; the others keep the base's motion (default 0,1,2,3,4,5,6)");
  a.calibrate_cmd
      ->add_option(
          "--family-regularisation", a.family_regularisation,
          "how near the base a family's throws stay (m^2 per (50 deg/s)^2 of burst change; default 1e-4)")
      ->check(CLI::NonNegativeNumber);
  a.calibrate_cmd
      ->add_option("--family-hand-open-search", a.family_hand_open_search,
                   "--family on: a family's throws may open the hand this many 10 ms steps before or after "
                   "its base's, where the planner expects the smaller miss over the release delay (default "
                   "2; 0: the base's step)")
      ->check(CLI::Range(0, throwing::kMaxHandOpenSearch));
  a.calibrate_cmd->add_option("--families-from", a.families_from,
                              "--family on: throw from the bases of an earlier calibration (its "
                              "OUT/families.json) instead of planning "
                              "new ones, e.g. with a model refined on its OUT/practice.lncd");
  a.calibrate_cmd
      ->add_option(
          "--path-residual", a.path_residual,
          "--family on: each family learns the mean of the measured minus the model's palm path over "
          "its release window from its practice throws, and plans and calibrates with it added "
          "(default off: it cost hits on the ideal profile)")
      ->check(CLI::IsMember({"on", "off"}));
  a.calibrate_cmd
      ->add_option(
          "--release-delay", a.release_delay,
          "the hand's release delay the planner weighs throws over: measured (default: the practice "
          "throws' own, from 10 of them on, where it differs from the configuration's; the bases are "
          "planned again over it and the model stores it) or config ([hand] release_delay_*)")
      ->check(CLI::IsMember({"measured", "config"}));
  a.calibrate_cmd->add_option(
      "--side", a.side,
      "MIN,MAX: practice only this far to the side (X) of the setup palm, m (default: all the envelope)");

  a.targets_cmd = commands.add(
      *t, "targets",
      "held-out targets for judging a calibration: drawn inside the envelope as practice targets are, never "
      "near one (a --targets CSV; no stack)",
      run);
  a.targets_cmd->add_option("--out", a.out, "the CSV to write (name,x,y,z)")->required();
  a.targets_cmd->add_option("--envelope", a.envelope, "envelope.json (default: the one --model holds)");
  a.targets_cmd->add_option("--model", a.model, "a model holding an envelope (a calibrated one does)");
  a.targets_cmd->add_option("--practice", a.practice_dirs,
                            "a `throw calibrate --out` directory whose practice targets to keep away from "
                            "(repeatable)");
  a.targets_cmd->add_option("--count", a.count, "how many targets (default 20)")->check(CLI::Range(1, 1000));
  a.targets_cmd->add_option("--seed", a.seed, "seed of the draw (default 1)");
  a.targets_cmd->add_option("--config", a.config, "lancio-rt's TOML configuration (the setup palm)");
  a.targets_cmd->add_option(
      "--ahead", a.ahead,
      "MIN,MAX: only this far ahead (Z) of the setup palm, m (default: all the envelope)");
  a.targets_cmd->add_option(
      "--side", a.side, "MIN,MAX: only this far to the side (X) of the setup palm, m (default: all of it)");
  a.targets_cmd->add_option("--margin", a.margin_m, "this far inside the envelope's edge, m (default 0.03)")
      ->check(CLI::NonNegativeNumber);
  a.targets_cmd
      ->add_option("--min-distance", a.min_distance_m,
                   "at least this far from every practice target, the default throw targets, --avoid's and "
                   "each other, m (default 0.05)")
      ->check(CLI::NonNegativeNumber);
  a.targets_cmd->add_option("--avoid", a.avoid_file, "CSV name,x,y,z of more targets to keep away from");
  return t;
}

ExitCode run_throw_job(ThrowJobArgs& a, const host::Endpoint& endpoint, bool json, std::ostream& out,
                       std::ostream& err) {
  try {
    if (a.targets_cmd && a.targets_cmd->parsed()) return TargetsJob(a, json, out).run();
    if (a.envelope_cmd && a.envelope_cmd->parsed()) return EnvelopeJob(a, endpoint, json, out, err).run();
    return CalibrateJob(a, endpoint, json, out, err).run();
  } catch (const std::exception& e) {
    fmt::print(err, "lancio: throw: {}\n", e.what());
    return exit_code_of(e);
  }
}

}  // namespace lancio::experiment
