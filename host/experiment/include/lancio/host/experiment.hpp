#pragma once
// lancio::experiment — `lancio experiment reach|throw` (docs/design.md "Experiments"; thesis
// sections 4.4-4.7, Tables 4.1-4.13, Figures 4.12-4.13). Host only: allocates, throws.
//
// What an experiment does. For each model (--model, repeatable), each target and (reach) each horizon:
//   1. plan (lancio::planner, force = true: the experiment runs what the optimiser gives, as the thesis did;
//   the
//      refusal the planner would have made without force is recorded as `refused`), write OUT/plans/ID.lncp +
//      .json;
//   2. run the plan on lancio-rt (upload with the model inline, so lancio-rt predicts in the loop; start; the
//      telemetry stream gives the tick of every plan step), while a recorder thread of this process listens
//      on the CAN interface and writes the run's frames to OUT/runs/ID/can.log (candump -l);
//   3. measure by reading that log back: ground truth from lancio-sim's TRUTH (true palm) and BALL frames,
//   the
//      hand-open POSITION_MOVEs lancio-rt sent, aligned by tick (below);
//   4. append the run to OUT/results.json (atomically, after every run), plot it (OUT/plots/ID-palm.svg,
//      ID-diff.svg), and at the end write OUT/report.md.
// All plans are made first, then all are run: the lockstep stack ticks as fast as the CPU allows even while
// it only holds the arm, so planning while it runs would both slow the optimiser (two cores) and fill
// lancio-sim's and lancio-rt's CAN logs with idle ticks.
//
// Tick alignment (tests/rt_hil/canlog.py). lancio-rt's tick N: it sends that tick's commands, then TICK(N);
// the simulator applies what it received before TICK(N), advances 10 ms, sends its state frames (TRUTH, BALL,
// ...) and TICK_DONE(N). So in the log a command frame after TICK(N-1) belongs to tick N (its "tx tick"), a
// state frame after TICK(N) is the state at the end of tick N. Telemetry record N carries the plan step whose
// commands went out in tick N, so the planner's predicted row k (the palm after u(k)) compares with TRUTH
// after TICK(tick of step k).
//
// The stack. If the endpoint (`lancio --socket PATH` / `--tcp`) answers a status request, that lancio-rt is
// used and the CAN interface is only listened to (where the host is not on the robot's bus, the measured palm
// of the telemetry is used instead: `source` says which). Otherwise lancio-sim and lancio-rt are started as
// child processes in lockstep on --can (default $LANCIO_CAN, else vcan0), in their own process group (a
// Ctrl-C reaches only `lancio`, which aborts the plan and then stops them in order), niced (the lockstep loop
// would otherwise starve this process's recorder on one CPU), with PR_SET_PDEATHSIG so that they die with
// `lancio` even when it is killed. They are terminated (SIGTERM, SIGKILL after 2 s) and reaped on every exit
// path. lancio-sim frees its ball once per process ("one open per run"), so a throw with our own stack
// restarts both first (sim seed = --seed + the run's index, so every throw has its own noise on `icub` and a
// resumed experiment reproduces it).
#include <array>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "lancio/common/protocol.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/client.hpp"
#include "lancio/host/commands.hpp"

namespace CLI {
class App;
}  // namespace CLI
namespace lancio::throwing {
struct ReleaseDelay;
}  // namespace lancio::throwing

namespace lancio::experiment {

using Vec3 = std::array<double, 3>;
inline constexpr double kToleranceM = 0.009;  // thesis: a reach succeeds when the final palm error is <= 9 mm
inline constexpr double kTickS = 0.01;        // lancio-rt's tick = plan step
inline constexpr double kThrowHitM = 0.05;    // a throw "lands on the target" within 5 cm
inline constexpr int kReachSettleTicks = 30;  // the "settled" error is read this long (0.3 s) after the plan
inline constexpr int kThrowWaitTicks =
    300;  // a throw waits this long (3 s) after the plan for the ball to land

// A bad targets file or results file: the message names FILE:LINE (or the field). `lancio` exits with 1.
struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// ---- targets ----------------------------------------------------------------------------------------------
struct ReachTarget {
  std::string name;  // letters, digits, '_', '-', '.' (it names files), at most 32 characters
  Vec3 xyz{};        // m, world frame (Y up)
};

// Table 4.1 of the thesis: SETUP, 02 .. 10, exact values.
std::vector<ReachTarget> thesis_targets();
// CSV `name,x,y,z` (m): '#' comments and blank lines skipped, an optional header row (x not a number) on the
// first data line. Errors (InputError) name FILE:LINE and the field: a missing or extra field, a number that
// does not parse or is not finite, a bad or duplicate name, no target at all.
std::vector<ReachTarget> parse_targets_csv(std::string_view text, const std::string& file);
std::vector<ReachTarget> read_targets_csv(const std::string& path);
// The five floor targets of a throw experiment: Y = 0, Z = setup Z + 0.2, 0.275, 0.35, 0.425, 0.5 m (the span
// the throws are asked to cover, in equal steps), X = setup X + 0.05, -0.05, 0.1, 0, 0.05 m (alternating
// within 0.1 m of the setup palm, so a calibration cannot fit one line through them); all inside the envelope
// `lancio throw envelope` measures with the default configuration (docs/performance.md gives their distances
// to its edge). Names T1 .. T5.
std::vector<ReachTarget> default_throw_targets(const Vec3& setup_palm);
// "50,100,200" -> {50, 100, 200}: each 2..1000 steps, no duplicates. Throws std::invalid_argument naming the
// item.
std::vector<int> parse_horizons(const std::string& text);

// ---- the thesis's results (Tables 4.1-4.13)
// -----------------------------------------------------------------
struct ThesisResult {
  Vec3 reached{};        // final palm, m (Tables 4.2-4.11)
  double d_xyz = 0;      // m
  double d_yz = 0;       // m
  bool success = false;  // the ✓ of Tables 4.12 / 4.13 as printed
};
// Table 4.1's number of a target (1 = SETUP .. 10), 0 if it is not one of them (name and coordinates within
// 0.05 mm).
int thesis_number(const ReachTarget& target);
// The thesis's result for (kind "narx"/"lstm", a Table 4.1 target, 50/100/200 steps), or nullopt. Table 4.10
// prints its NARX 200 row as "100": it is read as the 200 row it is.
std::optional<ThesisResult> thesis_result(std::string_view kind, const ReachTarget& target, int steps);

// ---- results
// -------------------------------------------------------------------------------------------------
struct ModelInfo {
  std::string label;  // "narx", "lstm"; "narx2" ... when several models share a kind
  std::string file;
  std::string kind;               // "narx" | "lstm"
  std::uint64_t fingerprint = 0;  // model::fingerprint of the file
  // The release-delay distribution its throws were planned over: measured by throw calibrate (the model's
  // attachment) or the configuration's, as text ("" for reaches and older results).
  std::string release_delay;
};

// Per plan step k: the planner's predicted palm and the true one at the end of step k; `actual` goes on past
// the plan (reach: the settling window; throw: until the ball landed), so actual.size() >= predicted.size().
struct Trajectory {
  std::vector<Vec3> predicted;
  std::vector<std::optional<Vec3>> actual;
};

// What the planner said (both tasks).
struct Planned {
  std::string plan_file;
  double seconds = 0;
  int evaluations = 0;
  std::string nlopt_result;
  double cost = 0, beta = 0;
  std::vector<std::string> warnings;  // every warning of the solve
  std::string refused;                // the refusal without --force ("" = it would have planned it)
};

// How the run went on the controller (both tasks).
struct Executed {
  // done | fault | upload_refused | start_refused | timeout | ended_early (lancio-rt left the plan, no fault)
  // | lost (the connection or our stack went away) | not_run
  std::string outcome = "not_run";
  std::string message;                                    // the reason of a refusal / timeout / loss
  std::string fault, fault_reason;                        // lancio-rt's fault, if one latched during the run
  std::uint64_t first_step_tick = 0, last_step_tick = 0;  // ticks of plan steps 0 and K-1 (0: not seen)
  int steps_seen = 0;                                     // plan steps recorded in the telemetry
  std::uint64_t telemetry_dropped = 0, can_frames = 0, can_dropped = 0;
  std::string can_log;         // OUT/runs/ID/can.log ("" when the CAN interface was not available)
  std::uint64_t sim_seed = 0;  // the lancio-sim seed of the run (own stack), 0 otherwise
  double wall_s = 0;
};

struct ReachRun {
  std::string id;  // "<model label>-<target>-<steps>"
  std::string model;
  std::uint64_t model_fingerprint = 0;
  ReachTarget target;
  int steps = 0;
  Planned planned;
  double predicted_error_m = 0;
  Vec3 predicted_final{};
  Executed executed;
  std::string source;           // "truth" (TRUTH frames) | "measured" (lancio-rt's palm) | "" (none)
  std::optional<Vec3> reached;  // at the end of the plan's last step
  std::optional<double> error_m, error_yz_m;
  bool success = false;         // error_m <= 9 mm
  std::optional<Vec3> settled;  // 0.3 s after the plan's end
  std::optional<double> settled_error_m;
  Trajectory trajectory;
};

struct ThrowRun {
  std::string id;  // "<model label>-<target>-<steps>"
  std::string model;
  std::uint64_t model_fingerprint = 0;
  ReachTarget target;
  int steps = 0;
  Planned planned;
  int leave_step = -1, release_step = -1;
  Vec3 release_point{}, release_velocity{}, predicted_landing{};
  double predicted_miss_m = 0, flight_time_s = 0, lead_s = robot::kHandOpenLeadS;
  Executed executed;
  // From the CAN log (ticks are lancio-rt's; "tick of step k" from the telemetry).
  std::optional<std::uint64_t> hand_open_tick;  // the tick lancio-rt sent the hand-open POSITION_MOVEs in
  int hand_open_frames = 0;                     // how many of joints 7..15 got one in that tick
  std::optional<std::uint64_t> release_step_tick, flying_tick, landed_tick;
  std::optional<int> lead_ticks;   // release-step tick - hand-open tick (lancio-rt's lead, 46 expected)
  std::optional<int> delay_ticks;  // flying tick + 1 - hand-open tick: the hand-open acts from the start of
                                   // its tick, the BALL state is the one at the end of the flying tick
  std::optional<Vec3> ball_release_point;  // BALL position in the first flying frame
  std::optional<Vec3> landing;             // BALL position in the first landed frame
  std::optional<double> landing_error_m;   // |landing - target|
  std::string source;                      // "ball" (BALL frames) | "" (none)
  Trajectory trajectory;
  // The primitive planner (planner "primitive"; "knots" is the thesis's formulation, without these).
  std::string planner = "knots";
  int hand_open_step = -1;
  double expected_miss_m = 0;    // over the release-delay distribution (the planner's cost)
  double landing_spread_m = 0;   // the landing's sd over that distribution, as the planner predicts it
  bool calibrated = false;       // planned with the model's landing calibration
  int path_residual_throws = 0;  // planned with its family's path residual, learned on this many throws
  std::optional<int> family;     // the model's throw family it was planned from (1-based), if it has families
  std::optional<double>
      envelope_distance_m;  // the target's signed distance to the envelope's edge (> 0 inside)
  // The release as measured (BALL and TRUTH frames): the instant the ball's parabola leaves the palm's path,
  // the release delay after the hand-open tick began, the ball's release velocity, the palm's at that
  // instant.
  std::optional<double> release_time_s, release_delay_s;  // plan time (step k spans [k, k+1) * 10 ms) / s
  std::optional<Vec3> ball_release_velocity, palm_release_velocity;
  // The model's palm at the measured release instant, the landing it implies (calibrated if the plan was),
  // and the ballistic landing from the ball's measured release state (a check of the measurement).
  std::optional<Vec3> model_release_point, model_release_velocity, model_landing, planned_landing_at_release,
      ballistic_landing;
  // The miss split: the model's error (landing - planned_landing_at_release) and the release timing's
  // (planned_landing_at_release - predicted_landing: where the model says the actual release instant moved
  // it), distances on the target's plane (X, Z).
  std::optional<double> model_error_m, timing_error_m;
  std::optional<double> release_velocity_error_m_s;  // |model_release_velocity - palm_release_velocity|
  // The arm's own sensitivity to the release instant (arm_timing below): the landing's sd over the release-
  // delay distribution, ballistic from the measured palm, and the share of that distribution that lands
  // within 5 cm. Beside landing_spread_m (the planner's prediction); the throw's luck is what separates the
  // share from whether it landed within 5 cm.
  std::optional<double> arm_landing_spread_m, arm_within_5cm_share;
  std::vector<Vec3> ball_path;  // BALL positions from the release to the landing
};

struct Results {
  std::vector<ModelInfo> models;
  // Settings the runs of each task were made with (compared on --resume): name -> value as text.
  std::map<std::string, std::string> reach_settings, throw_settings;
  std::string reach_stack, throw_stack;  // how the controller was reached
  std::vector<ReachRun> reach;
  std::vector<ThrowRun> throws;
};

std::string to_json(const Results& results);  // the text of results.json
// Parses results.json text. Throws InputError naming the file and the field at fault.
Results results_from_json(std::string_view text, const std::string& file);
// Reads and parses a results.json file (InputError naming it when it cannot be opened).
Results read_results(const std::string& path);
// Writes path via path.tmp + fsync + rename + fsync of the directory: a crash leaves the old or the new file.
void write_file_atomic(const std::string& path, std::string_view text);

// ---- report
// --------------------------------------------------------------------------------------------------- The
// Markdown report: reach (per model, the success table laid out like Tables 4.12/4.13 with the thesis's rows
// labelled "thesis" beside ours, median and max error per horizon, per-target tables like Tables 4.2-4.11
// with the thesis's rows) and throw (per target landing point, error, predicted landing, release step,
// measured hand-open lead and delay). plots_dir: the plots' directory relative to the report ("" = no plot
// links).
std::string render_report(const Results& results, const std::string& plots_dir = "plots");
// The summary `lancio experiment --json` prints for task "reach" or "throw".
std::string summary_json(const Results& results, std::string_view task);
// A short human table of the same.
std::string summary_text(const Results& results, std::string_view task);

// ---- SVG line plots
// --------------------------------------------------------------------------------------------
struct PlotSeries {
  std::string label, color;
  bool dashed = false;
  std::vector<double> x, y;  // same length; non-finite points are left out of the line
};
struct PlotPanel {
  std::string y_label;
  std::vector<PlotSeries> series;
};
// A self-contained SVG: panels stacked vertically over a shared x axis, one <polyline> per series that has at
// least one finite point (the legend draws <line>s, so the polylines are exactly the data).
std::string render_svg(const std::string& title, const std::string& x_label,
                       const std::vector<PlotPanel>& panels);
// Two-dimensional views at equal scale on both axes (a side view, a top view of the floor): paths, marked
// points with labels, and an optional filled region (the throwing envelope), side by side in one SVG.
struct ViewPath {
  std::string label, color;
  bool dashed = false;
  std::vector<std::array<double, 2>> points;  // non-finite points are left out
};
struct ViewMark {
  std::string label, color;
  std::array<double, 2> at{};
  char shape = 'o';  // 'o' circle, 'x' cross, '+' plus, 's' square
};
struct View {
  std::string title, x_label, y_label;
  std::vector<ViewPath> paths;
  std::vector<ViewMark> marks;
  std::vector<std::array<double, 2>> region;  // filled polygon (empty: none)
  std::string region_label;
};
std::string render_views(const std::string& title, const std::vector<View>& views);

// OUT/plots/ID-palm.svg (predicted vs actual palm X, Y, Z over time, Figure 4.12) and ID-diff.svg (actual -
// predicted per axis, Figure 4.13). Returns the two paths. Throws std::runtime_error if they cannot be
// written.
std::array<std::string, 2> write_run_plots(const std::string& plots_dir, const std::string& id,
                                           const std::string& title, const Trajectory& trajectory);

// OUT/plots/ID-throw.svg: a throw's side view (Z-Y) and top view (Z-X) at true scale: the palm's planned and
// actual paths, the planned release point and parabola, the ball's actual path, the target and the landing.
// Returns the path. Throws std::runtime_error if it cannot be written.
std::string write_throw_views(const std::string& plots_dir, const ThrowRun& run, const Vec3& setup_palm,
                              const std::string& title);

// ---- the CAN log of a run
// ------------------------------------------------------------------------------------
struct BallSample {
  std::uint64_t tick = 0;  // the state at the end of this tick
  Vec3 xyz{};
  can::BallState state = can::BallState::held;
};
struct HandCommand {
  std::uint64_t tick = 0;  // tx tick: the tick lancio-rt sent it in
  int joint = 0;           // 7..15
  double target_deg = 0;
};

// A run's candump log read back (lancio::can::parse_candump_line, lancio::can::decode) and cut at the TICK
// frames. Frames before the first TICK cannot be placed and are ignored; lines that do not parse are errors.
class RunLog {
 public:
  static RunLog parse(std::string_view text, const std::string& file);  // throws InputError naming FILE:LINE
  static RunLog read(const std::string& path);

  bool has_ticks() const { return ticks_ > 0; }
  std::size_t ticks() const { return ticks_; }
  std::optional<Vec3> truth_at(std::uint64_t tick) const;  // TRUTH at the end of tick
  std::optional<Vec3> palm_at(std::uint64_t tick) const;   // the tracker's PALM at the end of tick
  const std::vector<BallSample>& ball() const { return ball_; }
  // The first BALL sample in `state` at or after from_tick.
  std::optional<BallSample> first_ball(can::BallState state, std::uint64_t from_tick) const;
  // POSITION_MOVEs to the hand joints 7..15 sent in ticks [from_tick, to_tick].
  std::vector<HandCommand> hand_commands(std::uint64_t from_tick, std::uint64_t to_tick) const;

 private:
  std::size_t ticks_ = 0;
  std::map<std::uint64_t, Vec3> truth_, palm_;
  std::vector<BallSample> ball_;
  std::vector<HandCommand> hand_;
};

// The measurements of a run from its log and the telemetry's step ticks (step_ticks[k] = tick of plan step k,
// 0 if not seen; missing ticks are filled from the seen ones: in lockstep step k runs in tick first + k).
struct ReachMeasurement {
  std::optional<Vec3> reached, settled;
  std::vector<std::optional<Vec3>> actual;  // per step, then the settling window
};
ReachMeasurement measure_reach(const RunLog& log, const std::vector<std::uint64_t>& step_ticks,
                               int settle_ticks);

struct ThrowMeasurement {
  std::optional<std::uint64_t> hand_open_tick, release_step_tick, flying_tick, landed_tick;
  int hand_open_frames = 0;
  std::optional<Vec3> ball_release_point, landing;
  std::vector<std::optional<Vec3>> actual;  // TRUTH per step, then until landing (or wait_ticks)
  std::vector<Vec3> ball_path;              // BALL from the first flying frame to the landed one
  // The release instant (plan time, s): where the ball's parabola (two flying frames) meets the palm's path
  // (TRUTH, quadratic between ticks); lancio-sim lets the ball go at the palm with the palm's velocity, so
  // that is the instant to within the frames' resolution. The delay counts from the hand-open tick's start.
  std::optional<double> release_time_s, release_delay_s;
  std::optional<Vec3> ball_release_velocity, palm_release_point, palm_release_velocity;
};
ThrowMeasurement measure_throw(const RunLog& log, const std::vector<std::uint64_t>& step_ticks,
                               int release_step, int wait_ticks);

// Where the ball would have landed had the hand let go at each instant of the release-delay distribution
// after the hand-open (plan time hand_open_s): ballistic from the measured palm (actual, per step as a plan's
// predicted palm: actual[k] at (k + 1) 10 ms; y0 the palm at time 0) to the plane Y = target's. The landing's
// sd over the distribution, and the share of it within tolerance_m of the target (X, Z). nullopt when the
// palm was not measured around every instant of it.
struct ArmTiming {
  double landing_spread_m = 0, within_share = 0;
};
std::optional<ArmTiming> arm_timing(const std::vector<std::optional<Vec3>>& actual, const Vec3& y0,
                                    double hand_open_s, const throwing::ReleaseDelay& delay,
                                    const Vec3& target, double tolerance_m = kThrowHitM, int nodes = 41);

// ---- the `lancio experiment` subcommand
// -----------------------------------------------------------------------
struct ExperimentArgs {
  std::vector<std::string> models;
  std::string out, targets_file, horizons = "50,100,200", profile = "ideal";
  std::uint64_t seed = 1;
  std::string algorithm = "lbfgs";
  int knots = -1, max_evaluations = -1;                               // < 0: the planner's defaults
  double beta = -1, max_command_deg_s = -1, max_palm_speed_m_s = -1;  // < 0: the planner's defaults
  std::string config, sim_path, rt_path, can;
  bool resume = false, quiet = false;
  // reach: "on" (the reach plans lancio-rt corrects online by default) | "off" (plans marked not to be
  // corrected)
  std::string compensation = "on";
  // throw
  int steps = 100;
  std::string ball_offset;
  double lead_s = robot::kHandOpenLeadS, delay_s = robot::kReleaseDelayMeanS;
  // The throw planner: "primitive" (the default: release-delay robust, from the envelope's nearest throw or
  // random primitives, with the model's landing calibration) or "knots" (the thesis's formulation).
  std::string planner = "primitive", envelope;
  // throw: "off" (the default: the plans are not corrected) | "on" (lancio-rt corrects the throw online,
  // through the burst, as it corrects a reach)
  std::string throw_compensation = "off";
  bool no_calibration = false;
  // Set by callers that run an experiment themselves (lancio throw calibrate): the task without a parsed
  // subcommand, and the targets given directly.
  std::string task;
  std::optional<std::vector<ReachTarget>> target_list;
  // set by add_experiment
  CLI::App* reach_cmd = nullptr;
  CLI::App* throw_cmd = nullptr;
};
// Adds the verbs `experiment reach` and `experiment throw` with every option (bound to args, which must
// outlive the parse and the run) to commands; returns the group `experiment`. The verbs run
// run_experiment(args).
CLI::App* add_experiment(host::Commands& commands, ExperimentArgs& args);
// Runs the parsed one. Progress on err (one line per run), the summary on out (JSON if json). Returns ok
// (done), refused (refused / bad file / the experiment stopped: results.json keeps every finished run), usage
// (bad option), cannot_connect (cannot reach or start a controller), interrupted (SIGINT: the running plan
// aborted, results.json kept).
host::ExitCode run_experiment(ExperimentArgs& args, const host::Endpoint& endpoint, bool json,
                              std::ostream& out, std::ostream& err);

// ---- `lancio throw envelope` and `lancio throw calibrate`
// ---------------------------------------------------- envelope: a sweep of random throw primitives (the
// family lancio babbles throws with, every one releasing the
//   ball) executed on the stack (lancio-rt on lancio-sim when none answers), their landings read from the
//   BALL frames; the convex hull of the landings of throws that ran to the end without a fault is the
//   envelope: where this arm, with this configuration's speeds, zone and joint limits, can put the ball.
//   Writes OUT/envelope.json (after every throw, so --resume continues) and OUT/envelope.svg (the floor from
//   above: the region, the landings, the setup palm, the default targets).
// calibrate: practice throws at random targets inside the envelope (never within --min-distance of the
//   targets to avoid: the default throw targets and --avoid), planned by the primitive planner with the
//   calibration so far, run and measured as `lancio experiment throw` does (OUT/round-N/), the landing
//   calibration fitted on every practice throw so far at its measured release instant; --rounds times. With
//   --family on (the default) it first spreads throw families over the practice region, a base throw each
//   (OUT/families.json), plans every practice throw from its nearest family's base and fits one calibration
//   per family. Writes
//   --out-model: the model with the calibration and the envelope in its attachment, so `lancio experiment
//   throw
//   --model` and `lancio plan throw --model` use both with no other flag.
struct ThrowJobArgs {
  std::string out, profile = "ideal", config, sim_path, rt_path, can;
  std::uint64_t seed = 1;
  bool resume = false, quiet = false;
  int throws = 48, candidates = 1500, directions = 12;  // envelope
  double reach_m = 1.5;
  std::string model, envelope, out_model, avoid_file;  // calibrate
  int practice = 12, rounds = 2;
  double min_distance_m = 0.05, margin_m = 0.03, lambda = 1e-3, bandwidth_m = 0.15;
  // "MIN,MAX": practice targets only this far ahead (Z) / to the side (X) of the setup palm, m ("" =
  // anywhere)
  std::string ahead, side;
  // The throw families (throwing::ThrowFamily): "on" (the default) spreads families over the practice
  // region, each a base throw its nearest targets are planned from; "off" plans each throw freely.
  std::string family = "on", family_joints = "0,1,2,3,4,5,6", family_runup = "on";
  double family_regularisation = 1e-4;
  int families = 0;                 // 0: one per 0.08 m^2 of the practice region (at most 8)
  int family_hand_open_search = 2;  // throwing::ThrowFamily::hand_open_search of every family
  // "on": each family learns its path residual (throwing::PathResidual) with its calibration; "off": not
  std::string path_residual = "off";
  std::string release_delay = "measured";  // calibrate: measured | config (the planner's delay distribution)
  // A families.json of an earlier calibration (its OUT): this one throws from those bases instead of planning
  // its own, e.g. with a model refined on that calibration's practice throws
  std::string families_from;
  // targets: how many, and the `throw calibrate --out` directories whose practice targets they avoid
  int count = 20;
  std::vector<std::string> practice_dirs;
  CLI::App* envelope_cmd = nullptr;
  CLI::App* calibrate_cmd = nullptr;
  CLI::App* targets_cmd = nullptr;
};
// Adds the verbs `throw envelope`, `throw calibrate` and `throw targets` (options bound to args) to commands;
// returns `throw`.
CLI::App* add_throw_jobs(host::Commands& commands, ThrowJobArgs& args);
// Exit codes as run_experiment's.
host::ExitCode run_throw_job(ThrowJobArgs& args, const host::Endpoint& endpoint, bool json, std::ostream& out,
                             std::ostream& err);

// ---- `lancio stack -- CMD...` ----
// The one launcher of the HIL stack for scripts (hil/demo/with-stack, the HIL tests): lancio-sim and
// lancio-rt in lockstep on the CAN interface, started (lancio::launch) and made ready as the experiments
// start theirs (lancio-rt answering and up: ready, holding the setup posture, or running a plan --rt-arg gave
// it), then CMD with LANCIO_SOCKET = lancio-rt's socket (so `lancio` run by CMD talks to it) and
// LANCIO_SIM_PID / LANCIO_RT_PID, then both stopped (lancio-rt first). Run it where the CAN interface exists
// (hil/with-vcan).
struct StackArgs {
  std::string profile = "ideal", config, sim_path, rt_path, can, logs_dir;
  std::uint64_t seed = 1;
  bool log_can = false, quiet = false;
  // --check-stop: CMD's success also needs both children to exit 0 when stopped.
  bool check_stop = false;
  bool sim_reset = false;                      // lancio-rt --sim-reset
  std::vector<std::string> sim_args, rt_args;  // appended to lancio-sim's / lancio-rt's command line
  std::vector<std::string> command;            // CMD and its arguments
};
// Adds the verb `stack` (options bound to args) to commands.
CLI::App* add_stack(host::Commands& commands, StackArgs& args);
// Returns CMD's exit status as it is (as env(1) does: the one place a host verb returns a code that is not
// one of ExitCode's), or cannot_connect when the stack does not start (the logs stay), usage for a bad --sim
// / --rt; with check_stop, refused (1) when CMD succeeded but a child did not exit 0 when stopped.
host::ExitCode run_stack(const StackArgs& args, std::ostream& err);

}  // namespace lancio::experiment
