#pragma once
// lancio::babble — `lancio babble` (docs/design.md "Babbling"): motor babbling as a
// sequence of plans run by lancio-rt, one per trial, the telemetry recorded into a crash-safe dataset
// (host/dataset). Host only: allocates, throws.
//
// The trial generator (pure, deterministic). Trial i of a session with seed S and T trials:
//   - its seed is trial_seed(S, i) (splitmix64 of S and i), and every random draw of the trial comes from a
//     std::mt19937_64 seeded with it through our own uniform mapping (53 bits, no std:: distributions), so
//     the plan depends on (S, i, parameters) only: `--resume` regenerates exactly the same sequence;
//   - n = sinusoids_for(i, T) = 1 + floor(5 i / T) sinusoids per joint: 1 for the first fifth, ..., 5 for the
//     last fifth (the thesis);
//   - per joint j, n sinusoids with frequency f ~ U[freq_min, freq_max] Hz, phase ~ U[0, 2 pi), and weights
//     ~ U[0.2, 1] scaled so that the sum of the amplitudes is A_j = bound * U[0.5, 1], the bound being
//     max_amplitude_deg_s (velocity joints) or max_amplitude_nm (torque joints). |reference| <= A_j always.
//     For a velocity joint the position excursion of the reference, |integral of v| <= sum a_i / (pi f_i), is
//     further bounded by the joint's room from the setup posture to its soft limits minus the joint margin
//     (minus 2 deg of tracking slack): the amplitudes shrink if needed, so a velocity trial does not by
//     itself drive a joint into the margin (it still can through tracking error, and the torque joints can);
//   - the reference: command_j(t) = offset_j + fade(t) * sum_i a_i sin(2 pi f_i t + phi_i) with t = k dt at
//     the start of step k; fade is a raised cosine over the first fade_in_s (0.2 s), so every trial starts
//     from rest at the setup posture (a velocity step there would jerk the arm); offset_j is 0 for velocity
//     joints and torque_offset_nm[j] for torque joints (the holding torque: a torque-mode joint of an arm
//     without gravity compensation falls at 0 Nm);
//   - modes: velocity on every joint (deg/s), or with torque_shoulders torque (Nm) on joints 0-2 (shoulder
//     pitch, roll, yaw) and velocity on 3-6: the thesis's mixed mode.
// The plan (make_plan): dt, the steps' commands, predicted palm = the SETUP point at every step (as `lancio
// plan import` does without px,py,pz: the plan format refuses NaN and the trial has no model), target =
// SETUP, no release, model fingerprint 0. lancio-rt's predicted-trajectory check therefore passes trivially
// and it supervises the measured palm.
//
// A session (run_session): for each trial index not yet in the dataset, in order: make its plan, make sure
// lancio-rt is ready or holding (a latched fault is reset first), upload, start (lancio-rt's start does the
// move to the setup posture, waits until it settles, then executes the steps), and build the Trial from the
// telemetry stream (one connection, subscribed): the record with plan_step k and commands_sent gives
// steps[k] = {u(k) = commands, q(k) = joint_deg, y(k) = measured_palm}, all measured at the start of tick k
// (dataset.hpp's convention). The trial is interrupted and stored as discarded when
//   - the measured palm, or its extrapolation by its last velocity over lookahead_s, comes within
//     zone_margin_m of the safety zone's Y bounds (the host aborts the plan; reason "left the safety zone (Y
//     below 0.47 m)" / "(Y above 0.80 m)"), or lancio-rt latched safety_zone_measured itself (same reasons);
//   - a measured joint position, or its extrapolation, comes within joint_margin_deg of its soft limits (the
//     host aborts; reason "near the limit of joint J"), or lancio-rt latched joint_limit (same reason).
// The host-side zone margin interrupts a trial before lancio-rt has to. lancio-rt checks the measured palm
// only while a plan executes, so after a safety_zone_measured fault `lancio reset` holds the arm where it is
// and the next trial's setup move brings it back into the zone. A fault that a reset latches again (its cause
// persists) stops the session with exit 1; --resume continues once it is cleared.
// Other faults (board_silent, tracker_silent, can_error, setup_timeout, ...), lost telemetry records or a
// plan that ended early are not properties of the trial: lancio-rt is reset and the same trial is run again
// (at most `retries` times, then the session stops with exit 1). Each finished trial is appended with one
// write + fsync (DatasetWriter): after a crash or kill -9 the file reads back with every complete trial and
// `--resume` runs the missing indices. SIGINT: the running plan is aborted, the partial trial dropped, exit
// 130.
#include <array>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lancio/common/command.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/client.hpp"
#include "lancio/host/commands.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/host/throwing.hpp"

namespace CLI {
class App;
class Option;
}  // namespace CLI

namespace lancio::babble {

inline constexpr int kMaxSinusoids = 5;
inline constexpr int kTorqueShoulderJoints = 3;  // joints 0..2 with --torque-shoulders

struct GeneratorConfig {
  std::uint64_t seed = 1;
  std::uint32_t trials = 500;
  int steps = 500;
  std::uint32_t dt_us = 10000;
  double max_amplitude_deg_s = 30;  // velocity joints: bound of the sum of the amplitudes, deg/s
  double max_amplitude_nm = 1.0;    // torque joints: bound of the sum of the amplitudes, Nm
  double freq_min_hz = 0.5, freq_max_hz = 2.0;
  double fade_in_s = 0.2;
  bool torque_shoulders = false;
  std::array<double, kTorqueShoulderJoints> torque_offset_nm{};  // holding torque of joints 0..2
  // The setup posture and the soft limits: lancio-rt's (its --config file, given to `lancio babble --config`;
  // by default the arm's description, lancio/common/robot.hpp).
  robot::PerArmJoint<double> setup_deg = robot::kSetupDeg;
  robot::PerArmJoint<double> soft_min_deg = robot::kSoftMinDeg;
  robot::PerArmJoint<double> soft_max_deg = robot::kSoftMaxDeg;
  double joint_margin_deg = 5;
  double tracking_slack_deg =
      2;  // room kept free for tracking error when bounding a velocity joint's excursion

  // The regime. "sinusoids" (above, the thesis's) or "throws": each trial a throw primitive
  // (lancio/host/throwing.hpp) drawn at random: a move to a run-up posture within +-throw_runup_deg of the
  // setup posture (the wrists a third of it), a pause, a burst of 1..throw_max_shapes staggered raised
  // cosines of throw_burst_steps_min..max steps whose first peaks at throw_speed_min..max of each joint's
  // speed limit (random signs, the later ones up to half of it, never past the limit where they overlap), and
  // a tail at rest; the burst's excursion kept inside the soft limits minus the margins. A share
  // throw_release of the trials opens the hand at the burst's peak minus the mean release delay, so the ball
  // flies (lancio-sim hands it back for the next).
  std::string regime = "sinusoids";
  double throw_speed_min = 0.5, throw_speed_max = 1.0;  // of max_velocity_deg_s
  double throw_runup_deg = 35;
  int throw_burst_steps_min = 20, throw_burst_steps_max = 50;
  int throw_max_shapes = 3;
  double throw_release = 0.5;
  robot::PerArmJoint<double> max_velocity_deg_s = robot::kMaxVelocityDegS;  // lancio-rt's command limits
  double release_delay_mean_s = robot::kReleaseDelayMeanS;
  bool throws() const { return regime == "throws"; }

  plan::JointMode mode(int joint) const {
    return torque_shoulders && joint < kTorqueShoulderJoints ? plan::JointMode::torque
                                                             : plan::JointMode::velocity;
  }
};

// Throws std::invalid_argument naming the parameter when the configuration cannot make valid plans.
void check(const GeneratorConfig& config);

struct Sinusoid {
  double amplitude = 0;  // deg/s or Nm
  double freq_hz = 0;
  double phase_rad = 0;
};

struct JointReference {
  plan::JointMode mode = plan::JointMode::velocity;
  double offset = 0;                   // added after the fade (torque joints: the holding torque)
  std::vector<Sinusoid> sinusoids;     // n of them
  double amplitude_sum() const;        // sum of |amplitude|: the bound of |value - offset|
  double excursion_bound_deg() const;  // velocity joints: sum a_i / (pi f_i), the bound of |integral|
};

struct TrialReference {
  std::uint32_t index = 0;
  std::uint64_t seed = 0;
  int sinusoids = 0;
  double fade_in_s = 0.2;
  robot::PerArmJoint<JointReference> joints;
  // The command of joint j at time t (s from the start of the trial).
  double value(int joint, double t) const;
};

std::uint64_t trial_seed(std::uint64_t session_seed, std::uint32_t index);
int sinusoids_for(std::uint32_t index, std::uint32_t trials);  // 1..5
TrialReference make_reference(const GeneratorConfig& config, std::uint32_t index);
std::unique_ptr<plan::Plan> make_plan(const GeneratorConfig& config, const TrialReference& reference);
// The throws regime: trial i's primitive (from (seed, i) only) and its plan (release_step when it opens the
// hand).
throwing::PrimitiveFamily throw_family(const GeneratorConfig& config);
throwing::Primitive make_throw_primitive(const GeneratorConfig& config, std::uint32_t index);
std::unique_ptr<plan::Plan> make_throw_plan(const GeneratorConfig& config,
                                            const throwing::Primitive& primitive);

// The generator's parameters as the dataset description records them (JSON text), and back. parse throws
// std::invalid_argument for a description that is not a babble session's.
std::string describe(const GeneratorConfig& config);
GeneratorConfig parse_description(const std::string& description);

// ---- building a trial from the telemetry stream (pure: unit-tested without a controller)
// --------------------
struct Limits {
  robot::PerArmJoint<double> soft_min_deg{}, soft_max_deg{};
  double joint_margin_deg = 5;
  double zone_y_min = robot::kZone.y_min, zone_y_max = robot::kZone.y_max;
  double zone_margin_m = 0.02;
  // The interruption looks ahead: the palm's Y and each joint extrapolated by their last step's velocity over
  // this time must stay out of the margins too. The host sees the telemetry some ticks late (lancio-rt's
  // telemetry writer batches every 20 ms of wall time; in lockstep that is several ticks), and a zone fault
  // latched by lancio-rt itself costs a reset (see the top of this file).
  double lookahead_s = 0.2;
  double dt_s = 0.01;  // the controller's tick
};
Limits limits_of(const GeneratorConfig& config, double zone_margin_m, double lookahead_s = 0.2);

class TrialAssembler {
 public:
  enum class Verdict {
    pending,      // keep feeding
    complete,     // every step recorded, nothing wrong: keep the trial
    discard,      // interrupt (abort the plan) and store as discarded: reason()
    fault,        // lancio-rt latched a fault (ask its status for the name, then classify_fault)
    lost,         // telemetry records were lost or a step is missing: run the trial again
    ended_early,  // lancio-rt left the plan before its last step (aborted by someone else): run it again
  };
  // Records with tick <= after_tick (those before the start request) are ignored. dropped_before: the
  // subscription's dropped count before the start.
  TrialAssembler(const dataset::TrialMeta& meta, int steps, const Limits& limits, std::uint64_t after_tick,
                 std::uint64_t dropped_before);
  Verdict feed(const command::TelemetrySample& sample);
  const std::string& reason() const { return reason_; }
  dataset::Trial& trial() { return trial_; }
  std::uint64_t first_tick() const { return first_tick_; }  // the first record used (0: none)
  std::uint64_t last_tick() const { return last_tick_; }

 private:
  dataset::Trial trial_;
  int steps_;
  Limits limits_;
  std::uint64_t after_tick_, dropped_before_;
  std::uint64_t first_tick_ = 0, last_tick_ = 0;
  bool executing_ = false;
  std::uint64_t prev_tick_ = 0;
  std::string reason_;
};

// The discard reason of a lancio-rt fault (its status' fault name and measured palm), or nullopt when the
// fault is not the trial's doing (the trial is then run again).
std::optional<std::string> classify_fault(std::string_view fault_name, const std::string& fault_reason,
                                          const std::array<double, 3>& palm, const Limits& limits);

// ---- the session
// ----------------------------------------------------------------------------------------------
struct SessionOptions {
  std::string out;
  GeneratorConfig generator;
  bool resume = false;
  double zone_y_min = robot::kZone.y_min,
         zone_y_max = robot::kZone.y_max;  // lancio-rt's safety zone (--config)
  double zone_margin_m = 0.02;
  double lookahead_s = 0.2;
  // An interrupted trial keeps what it measured up to keep_before_s before the interruption, as a kept,
  // shorter trial (its reason says "truncated: ..."), when at least keep_min_s remain; otherwise, or with
  // keep_before_s < 0, it is stored as discarded, as the thesis did. Safety is unchanged: the trial is still
  // interrupted there.
  double keep_before_s = 0.2, keep_min_s = 0.5;
  int retries = 2;              // runs of the same trial after a fault that is not the trial's doing
  double stall_timeout_s = 30;  // no telemetry record for this long (wall): the controller is not answering
  // Run only these trial indices (a stack's share of a `--stacks` session, `--only-trials`); empty: all.
  std::vector<std::uint32_t> only;
  std::ostream* progress = nullptr;  // progress bar / lines (stderr); nullptr = none
  bool progress_tty = false;         // redraw one line (\r) instead of printing a line per trial
};

struct SessionResult {
  host::ExitCode exit_code = host::ExitCode::ok;             // ok done, refused stopped, interrupted
  std::size_t trials_in_file = 0, kept = 0, discarded = 0;   // the whole file
  std::size_t run_kept = 0, run_discarded = 0, retried = 0;  // this invocation
  std::size_t run_truncated = 0;                             // this invocation: kept up to their interruption
  double run_recorded_s = 0, run_kept_s = 0;                 // this invocation: plan seconds measured / kept
  // This invocation: wall time, lancio-rt's ticks (simulated time in lockstep) from start to the last record,
  // and the part of them that were recorded plan steps.
  double wall_s = 0, simulated_s = 0, plan_s = 0;
  std::vector<std::pair<std::string, std::size_t>> discard_reasons;  // the whole file
  std::string message;                                               // why it stopped (exit 1)
  int stacks = 0;  // stacks of its own it ran on (`--stacks`); 0: the lancio-rt at the endpoint
};

// Runs the session against lancio-rt at endpoint. Throws host::ConnectError / ProtocolError (connection),
// dataset::DatasetError (file), std::invalid_argument (options, or --resume parameters that do not match).
// interrupted: polled between records; when it becomes true the plan is aborted and exit_code is interrupted.
SessionResult run_session(const SessionOptions& options, const host::Endpoint& endpoint,
                          const std::function<bool()>& interrupted);

// ---- the `lancio babble` subcommand
// ----------------------------------------------------------------------------
struct BabbleArgs {
  SessionOptions session;
  std::string
      config_path;  // lancio-rt's TOML: the setup posture, soft limits, command limits and safety zone
  std::string torque_offset_text;  // "a,b,c"
  std::string throw_speed_text;    // "min,max"
  CLI::Option* lookahead_option = nullptr;
  bool quiet = false;
  // Options whose values must match the dataset's on --resume when given explicitly.
  std::vector<std::pair<CLI::Option*, std::string>> generator_options;
  std::string only_trials_text;  // --only-trials "0,2,5-9"
  // --stacks K (babble_stacks.hpp): the session on K stacks of its own, each started as `[WRAPPER] lancio
  // stack --sim-reset --can IF ... -- lancio babble ...`.
  int stacks = 0;
  std::string stack_wrapper;            // e.g. hil/with-vcan ("" = run here, on K interfaces)
  std::vector<std::string> stack_cans;  // the stacks' interfaces (default $LANCIO_CAN $LANCIO_CAN_EXTRA)
  std::string profile = "ideal", sim_path, rt_path, logs_dir;
  std::uint64_t sim_seed = 1;
};
// Adds `babble` (with every option, bound to args, which must outlive the parse and the run) to commands and
// returns it; when it is the verb given, it runs run_babble(args) against the CLI's endpoint.
CLI::App* add_babble(host::Commands& commands, BabbleArgs& args);
// Runs it: progress on err (a bar when err is a terminal), the summary on out (JSON if json). Returns ok,
// refused (refused, stopped, bad dataset), usage (bad option), interrupted (SIGINT); cannot connect is thrown
// as host::ConnectError.
host::ExitCode run_babble(BabbleArgs& args, const host::Endpoint& endpoint, bool json, std::ostream& out,
                          std::ostream& err);

}  // namespace lancio::babble
