#pragma once
// lancio::planner — reach and throw plans by optimisation through a learned forward model (docs/design.md
// "Method"; thesis sections 2.5, 4.4-4.7). Host only: allocates, throws.
//
// Decision variables. The commands u(k), k = 0..K-1 (K = horizon steps at dt = 10 ms) of the planned joints
// (the others stay 0), either one value per step and joint (the thesis's formulation, `knots = 0`) or `knots`
// values per joint at evenly spaced whole steps s_i = round(i (K-1) / (n-1)), 0 = s_0 < ... < s_{n-1} = K-1,
// linearly interpolated in between
// (u = B c with a fixed K x n interpolation matrix B, so dL/dc = B^T dL/du). Bounds |u_j| <= max_command[j].
//
// The model. ForwardModel runs the same equations as the firmware kernel (host/narx NarxNet rollout,
// host/lstm Rollout; both agree with common/inference.hpp to ~1e-15) from the setup posture at rest; row k of
// the predicted trajectory Y (K x 3, m) is the palm after u(k). The gradient of the whole rollout w.r.t.
// every command is back-propagation through time (the adjoint), never finite differences.
//
// Costs (units: metres for positions, rad/s for velocity commands, Nm for torque ones inside the cost):
//   reach:  ||Y(K-1) - x_des||^2 + beta * ||U(1:K-1) - U(0:K-2)||_2              (thesis eq. 2.15-2.16)
//   throw:  min_k D_k + beta * ||U(1:K-1) - U(0:K-2)||_2, D_k = min_T>=0 ||P_k(T) - x_des||^2 (eq. 2.18-2.22)
// where ||.||_2 is the 2-norm of the whole stacked difference vector as in eq. 2.15 (smoothed near 0 as
// sqrt(s^2 + eps^2) so the gradient exists at the all-zero start), and P_k(T) = b_k + v_k T - g T^2/2 e_Y is
// the ball's parabola from the ball centre b_k = Y(k) + ball_offset and the velocity v_k = (Y(k) - Y(k-1)) /
// dt. With `rest_ends` (off by default) the differences also include u(-1) = 0 -> u(0) and u(K-1) -> u(K) = 0
// (the arm is at rest before the plan and lancio-rt stops it after). Measured on lancio-sim with the thesis's
// beta that variant trades 10-16 mm of final error for the gentler start, so the default is eq. 2.15 as
// written: the boards' acceleration limit (5000 deg/s^2) shapes the first step, and the models predict it
// (see docs/performance.md). Command bounds: lancio-rt's max_velocity_deg_s, and `max_command_deg_s` if
// given, and by default the range the model was trained on, |offset| + model_range_sigma * scale of its input
// normalisation per joint (babbling with a 30 deg/s amplitude gives ~11 deg/s scale, so ~28 deg/s): outside
// it the model extrapolates. Both costs add penalties (weight 1e3, quadratic in the violation) that keep the
// predicted palm inside the safety zone minus a margin and the integrated joint excursion q_setup + dt *
// cumsum(u) inside the soft joint limits minus a margin (lancio-rt would refuse or fault on either), and the
// predicted palm speed |Y(k) - Y(k-1)| / dt below max_palm_speed_m_s: a learned model is only right where its
// babbling went, and an optimiser finds the model's errors first. Measured: a throw planned without this
// bound through a NARX trained on palm speeds up to 0.49 m/s asked for 2-4 m/s and lancio-rt stopped every
// one on model deviation.
//
// Release timing (throw). lancio-rt fires the hand-open command `hand_open_lead_s` (0.46 s, the thesis's
// bound: the hand needs at most 0.425 s) before the plan's release step. The simulated (and the thesis's
// measured) hand lets the ball go `hand_open_delay_s` (0.37 s mean) after the command, ballistically with the
// palm's velocity at that instant. The throw cost therefore scores the parabola of the step the ball is
// expected to leave at, k_leave, and the plan's release_step is k_leave + round((lead - delay) / dt): the
// step by which the hand is surely open, the thesis's "release point" the 0.46 s lead counts back from.
// k_leave ranges over [round(delay / dt), K-1 - round((lead - delay) / dt)], so the hand-open command is
// never before step 0.
#include <Eigen/Core>
#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/exit_code.hpp"
#include "lancio/host/throwing.hpp"

namespace lancio::planner {

using Vec3 = std::array<double, 3>;
using Vec7 = robot::PerArmJoint<double>;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

inline constexpr double kSuccessToleranceM = 0.009;  // thesis: final palm error <= 9 mm
inline constexpr double kGravity = 9.81;             // m/s^2, along -Y (the world frame's Y is up)
inline constexpr double kDt = 0.01;                  // s, plan and model step

// A target the planner refuses (outside the safety zone, beyond the model's reach, no release window) or bad
// options. The message names what is wrong and the numbers; nothing is written. `lancio` exits with 1.
struct PlanRefused : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// ---- the model ------------------------------------------------------------------------------------------
// Trajectory loss: Y (K x 3) -> loss; fills dL/dY (K x 3, pre-sized, zeroed).
using TrajectoryLoss = std::function<double(const RowMatrix& Y, RowMatrix& dL_dY)>;

class ForwardModel {
 public:
  // NARX or LSTM (throws std::invalid_argument naming the problem for anything else or a model that does not
  // bind to the kernels). setup_palm: the rest output a NARX starts from (lancio-rt resets its predictor with
  // the setup palm and a zero command); an LSTM starts from h = c = 0.
  static std::unique_ptr<ForwardModel> create(const model::Model& m, const Vec3& setup_palm);
  virtual ~ForwardModel() = default;

  virtual model::Kind kind() const = 0;
  std::uint64_t fingerprint() const { return fingerprint_; }
  const model::Normalisation<robot::kArmJoints>& input_normalisation() const { return input_norm_; }

  // U: K x 7 commands (deg/s or Nm, as the plan stores them) -> Y: K x 3 palm (m).
  virtual RowMatrix predict(const RowMatrix& U) = 0;
  // forward + loss + backward: returns loss(Y); writes dL/dU (K x 7, per deg/s or Nm) and Y if asked.
  virtual double loss_and_gradient(const RowMatrix& U, const TrajectoryLoss& loss, RowMatrix* dL_dU,
                                   RowMatrix* Y = nullptr) = 0;

 protected:
  std::uint64_t fingerprint_ = 0;
  model::Normalisation<robot::kArmJoints> input_norm_{};
};

// ---- options ---------------------------------------------------------------------------------------------
enum class Algorithm { slsqp, ccsaq, mma, lbfgs };
Algorithm parse_algorithm(const std::string& name);  // throws PlanRefused listing the valid names
std::string to_string(Algorithm a);

// What the controller allows (lancio-rt's [arm] and [safety] configuration; defaults = the arm's description,
// lancio/common/robot.hpp, which are lancio-rt's defaults).
struct Limits {
  Vec7 max_command = robot::kMaxVelocityDegS;  // deg/s (velocity joints)
  Vec7 setup_deg = robot::kSetupDeg;
  Vec7 soft_min_deg = robot::kSoftMinDeg;
  Vec7 soft_max_deg = robot::kSoftMaxDeg;
  Vec3 setup_palm = robot::kSetupPalm;
  double zone_y_min = robot::kZone.y_min, zone_y_max = robot::kZone.y_max;
  double zone_margin_m = 0.01;    // the predicted palm is kept this far inside the zone
  double joint_margin_deg = 3.0;  // and the integrated joints this far inside the soft limits
  // The hand ([hand] release_delay_*): what the throw planner weighs a landing over.
  throwing::ReleaseDelay release_delay{robot::kReleaseDelayMeanS, robot::kReleaseDelaySdS,
                                       robot::kReleaseDelayMinS, robot::kReleaseDelayMaxS};
};
// Reads lancio-rt's TOML configuration with lancio-rt's own loader and validation
// (lancio/config/rt_config_file.hpp), so a file lancio-rt refuses is refused here too, and takes [arm]
// max_velocity_deg_s, setup_deg, soft_min_deg, soft_max_deg, setup_palm, [safety] zone_y and [hand]
// release_delay_*. Throws
// PlanRefused naming the file, the key and the problem.
Limits limits_from_config(const std::string& toml_path);

struct CommonOptions {
  int steps = 100;   // horizon K (<= plan::kMaxSteps)
  double beta = -1;  // < 0: the default for the model kind (reach: NARX 0.005, LSTM 0.001)
  Algorithm algorithm =
      Algorithm::lbfgs;  // measured fastest and most accurate (docs/performance.md "Planning")
  int knots = 10;        // 0: one variable per step and joint (the thesis's formulation)
  robot::PerArmJoint<bool> joints{true, true, true, true, true, true, true};  // which joints the plan moves
  double max_command_deg_s = -1;   // <= 0: Limits::max_command only; else also |u| <= this
  double model_range_sigma = 2.5;  // also |u_j| <= |offset_j| + this * scale_j (model input); <= 0: off
  bool rest_ends = false;          // smoothness also includes the steps from rest and back to rest
  double max_palm_speed_m_s =
      0.5;                    // predicted palm speed bound (penalty); <= 0: off. Default: about the fastest
                              // palm motion of `make demo`'s babbling (0.49 m/s); raise it with faster data
  int max_evaluations = 400;  // objective + gradient evaluations (NLopt maxeval)
  double ftol_rel = 1e-10, xtol_rel = 1e-8;
  double max_seconds = 120;  // NLopt maxtime
  bool force = false;        // plan even when the target is refused (the message becomes a warning)
  Limits limits;
  std::ostream* progress = nullptr;  // one line per 50 evaluations: evaluation, cost, predicted error
};

struct ReachOptions : CommonOptions {
  Vec3 target{};
  double tolerance_m = kSuccessToleranceM;  // refuse if the predicted final error is above (unless force)
};

struct ThrowOptions : CommonOptions {
  ThrowOptions() { steps = 100; }
  Vec3 target{};
  Vec3 ball_offset{0, 0, 0};  // ball centre - palm centre (m, world frame) while held
  double hand_open_lead_s =
      robot::kHandOpenLeadS;  // written into the plan; lancio-rt fires the hand-open this early
  double hand_open_delay_s = robot::kReleaseDelayMeanS;  // expected command-to-release time of the hand
  double gravity = kGravity;
  double tolerance_m = 0.05;  // refuse if the predicted miss (closest approach) is above (unless force)
};

// ---- results ---------------------------------------------------------------------------------------------
struct Solve {
  std::string algorithm;  // "slsqp", ...
  int variables = 0, evaluations = 0;
  double seconds = 0;                 // wall time of the optimisation
  double cost = 0;                    // final objective
  double smoothness = 0;              // ||dU||_2 term before beta (rad/s)
  std::string nlopt_result;           // e.g. "FTOL_REACHED", "MAXEVAL_REACHED"
  std::vector<std::string> warnings;  // refusals overridden by --force, penalties left active
};

struct ReachResult {
  RowMatrix commands;   // K x 7 (deg/s)
  RowMatrix predicted;  // K x 3 (m)
  Vec3 target{};
  double predicted_error_m = 0;  // |Y(K-1) - target|
  double beta = 0;
  Solve solve;
};

struct ThrowResult {
  RowMatrix commands, predicted;
  Vec3 target{};
  int leave_step = -1;          // the step the ball is expected to leave at (its parabola was scored)
  int release_step = -1;        // the plan's release step (leave_step + (lead - delay) / dt)
  Vec3 release_point{};         // ball centre at leave_step (m)
  Vec3 release_velocity{};      // m/s at leave_step
  Vec3 predicted_landing{};     // where the parabola crosses the target's height (Y = target Y)
  double flight_time_s = 0;     // to the closest approach
  double predicted_miss_m = 0;  // sqrt(D_throw): closest approach of the best parabola to the target
  double hand_open_lead_s = robot::kHandOpenLeadS;
  double beta = 0;
  Solve solve;
};

// Throws PlanRefused: target outside the safety zone (reach), predicted error above tolerance, bad options.
ReachResult plan_reach(ForwardModel& model, const ReachOptions& options);
ThrowResult plan_throw(ForwardModel& model, const ThrowOptions& options);

// The plan files lancio-rt runs (all joints in velocity mode; predicted palm = the rollout; fingerprint of
// the model; reach: no release; throw: release_step and hand_open_lead). The plan format has no field for the
// throw's release point, velocity and predicted landing: those go into the JSON beside the plan (to_json).
std::unique_ptr<plan::Plan> to_plan(const ReachResult& r, std::uint64_t model_fingerprint);
std::unique_ptr<plan::Plan> to_plan(const ThrowResult& r, std::uint64_t model_fingerprint);
std::string to_json(const ReachResult& r);  // summary (no per-step arrays)
std::string to_json(const ThrowResult& r);

// ---- cost pieces (exposed for the unit tests)
// ---------------------------------------------------------------- Closest approach of the parabola b + v T -
// g T^2/2 e_Y (T >= 0) to x: returns min_T ||P(T) - x||^2 and writes T* and the gradients w.r.t. b and v
// (envelope theorem: dD/dT = 0 at an interior T*, T* = 0 at the boundary).
double parabola_distance2(const Vec3& b, const Vec3& v, const Vec3& x, double g, double* t_star = nullptr,
                          Vec3* d_b = nullptr, Vec3* d_v = nullptr);
// The smoothed 2-norm of the stacked differences of U's rows (in rad/s for velocity commands) and its
// gradient w.r.t. U (per deg/s). eps in rad/s. rest_ends: also the differences u(0) - 0 and 0 - u(K-1).
double smoothness(const RowMatrix& U_deg, RowMatrix* dU = nullptr, double eps = 1e-6, bool rest_ends = false);
// The command bound per joint the options give for this model (deg/s).
Vec7 command_bounds(const ForwardModel& model, const CommonOptions& options);
// Linear interpolation matrix (K x n) of the knot parametrisation; n = 0 or n >= K gives the identity.
Eigen::MatrixXd knot_basis(int steps, int knots);

// Objective of reach / throw as the optimiser sees it (variables x = knot or per-step values of the planned
// joints, in deg/s, joint-major: x[j * n + i]): cost and gradient. Exposed so tests compare the analytic
// gradient with finite differences of the same function.
class Objective {
 public:
  virtual ~Objective() = default;
  virtual int variables() const = 0;
  virtual double evaluate(const std::vector<double>& x, std::vector<double>* grad) = 0;
  virtual RowMatrix commands_of(const std::vector<double>& x) const = 0;  // K x 7
};
std::unique_ptr<Objective> reach_objective(ForwardModel& model, const ReachOptions& options);
std::unique_ptr<Objective> throw_objective(ForwardModel& model, const ThrowOptions& options);

// ---- throws by primitive (the default throw planner)
// --------------------------------------------------------- The plan is a throw primitive
// (lancio/host/throwing.hpp): run-up displacement and burst peak per planned joint, 14 variables at most, its
// step counts those of the initial guess. The cost is the expected squared landing miss (X and Z on the
// target's plane) over the hand's release-delay distribution (quadrature of `delay`), the ball leaving at h
// dt + delay with the palm's state at that instant (throwing::palm_at of the model's predicted trajectory),
// the landing corrected by the calibration if one is given; plus the safety-zone and joint-limit penalties of
// the knot planner. The hand-open step h is searched around the initial guess's (or, when it has none, so
// that the mean release falls at the burst's peak): screened at the guess, the best three optimised by L-BFGS
// with the analytic gradient (BPTT through the model, the primitive's linear bases), the best polished at its
// neighbours inside the screened window (so h stays within hand_open_search of the guess's). The plan's
// release_step is h + round(lead / dt), so lancio-rt sends the hand-open in tick h.
struct PrimitiveThrowOptions {
  Vec3 target{};
  throwing::Primitive initial;   // the guess (e.g. the nearest envelope primitive)
  throwing::ReleaseDelay delay;  // the hand (robot description)
  int delay_nodes = 9;
  double hand_open_lead_s = 0.46;                           // must cover the longest delay
  int hand_open_search = 8;                                 // hand-open steps screened: the guess's +- this
  Vec7 max_burst_deg_s{200, 200, 200, 200, 100, 100, 100};  // also bounded by limits.max_command
  double max_runup_deg = 40;  // per joint, and inside the soft limits minus limits.joint_margin_deg
  // Stay near the guess: regularisation * sum_j ((runup_j - guess_j) / 10 deg)^2 + ((burst_j - guess_j) / 50
  // deg/s)^2 (m^2, added to the expected squared miss). Throws have more joints than the landing has
  // coordinates; without it the optimiser wanders along the directions that do not move the landing,
  // following the model's errors, and neighbouring targets get unrelated plans (whose errors a calibration
  // cannot learn).
  double regularisation = 1e-5;
  bool plan_runup = true;        // false: keep the guess's run-up posture, plan the burst only
  bool fixed_hand_open = false;  // true: the guess's hand-open step, not searched (a throw family's)
  std::array<bool, 7> joints{true, true, true, true, true, true, true};
  const throwing::Calibration* calibration = nullptr;
  // Added to the model's predicted palm before the release state is taken (a throw family's, learned with its
  // calibration; throwing.hpp PathResidual): the plan's predicted palm includes it.
  const throwing::PathResidual* path_residual = nullptr;
  const throwing::Envelope* envelope = nullptr;  // a target outside it is refused (unless force)
  Limits limits;
  int max_evaluations = 200;  // per optimisation
  double max_seconds = 30;
  double tolerance_m = 0.05;  // refuse when the expected miss is larger (unless force)
  bool force = false;
};
struct PrimitiveThrowResult {
  throwing::Primitive primitive;  // with its hand_open_step
  RowMatrix commands, predicted;  // K x 7 (deg/s), K x 3 (m)
  Vec3 target{};
  int release_step = -1;  // hand_open_step + round(lead / dt)
  double hand_open_lead_s = 0.46;
  Vec3 release_point{}, release_velocity{};  // the palm at the mean delay
  Vec3 predicted_landing{};                  // from them (calibrated if a calibration was given)
  double flight_time_s = 0;
  double expected_miss_m = 0;   // sqrt of the expected squared miss over the delay distribution
  double nominal_miss_m = 0;    // at the mean delay
  double landing_spread_m = 0;  // sd of the landing over the delay distribution (release timing)
  bool calibrated = false;
  int path_residual_throws = 0;  // the path residual it was planned with: practice throws it is learned on
  throwing::ReleaseDelay release_delay;  // the distribution expected_miss_m is over
  int family = -1;                       // the throw family it was planned from (0-based; -1: none)
  std::optional<double>
      envelope_distance_m;  // signed distance of the target to the envelope's edge (> 0 inside)
  Solve solve;
};
PrimitiveThrowResult plan_throw_primitive(ForwardModel& model, const PrimitiveThrowOptions& options);

// ---- a model file as the host reads and writes it (with its attachment)
// ---------------------------------------
struct ModelFile {
  std::unique_ptr<model::Model> model;
  std::vector<std::uint8_t> bytes;                              // the file
  std::string attachment;                                       // its attachment (JSON text), "" if none
  std::optional<throwing::Calibration> calibration;             // the attachment's "throw_calibration"
  std::optional<throwing::EnvelopeFile> envelope;               // the attachment's "throw_envelope"
  std::vector<throwing::ThrowFamily> families;                  // the attachment's "throw_families"
  std::optional<throwing::MeasuredReleaseDelay> release_delay;  // the attachment's "throw_release_delay"
};
// Throws PlanRefused naming the file and what is wrong (not a model, a bad calibration, family, release delay
// or envelope in the attachment).
ModelFile read_model_file(const std::string& path);
// The attachment with "throw_calibration" set to c (the rest kept), as JSON text.
std::string attachment_with_calibration(const std::string& attachment, const throwing::Calibration& c);
// The attachment with "throw_envelope" set to e (the rest kept), as JSON text. The envelope's throws are
// trimmed to the landed ones, then to the nearest to its boundary's centroid, until the attachment fits.
std::string attachment_with_envelope(const std::string& attachment, const throwing::EnvelopeFile& e);
// The attachment with "throw_families" set to f (the rest kept), as JSON text.
std::string attachment_with_families(const std::string& attachment,
                                     const std::vector<throwing::ThrowFamily>& f);
// The attachment with "throw_release_delay" set to d (removed for nullopt; the rest kept), as JSON text.
std::string attachment_with_release_delay(const std::string& attachment,
                                          const std::optional<throwing::MeasuredReleaseDelay>& d);
// limits with the release delay a model's calibration measured, when it has one (the configuration's
// otherwise); where_from (optional) says which, as a person reads it.
Limits with_release_delay(Limits limits, const std::optional<throwing::MeasuredReleaseDelay>& measured,
                          std::string* where_from = nullptr);
// Writes model + attachment to path atomically (path.tmp, fsync, rename). Throws std::runtime_error.
void write_model_file(const std::string& path, const model::Model& m, const std::string& attachment);

// ---- where a throw plan starts
// ------------------------------------------------------------------------------- The primitive options for a
// target from the limits (their release-delay distribution), an envelope (optional: its nearest landed throw
// is the guess, and a target outside it is refused) and a calibration (optional). With no envelope the guess
// is the best of `candidates` random primitives of the babbling family (throwing::random_primitive) by their
// predicted landing through the model. The guess gets at least min_shapes burst shapes (zero ones added: a
// second shape lets the planner shape the burst for the release delay). With throw families
// (throwing::ThrowFamily) the guess is the base of the family nearest the target, whatever the envelope: the
// hand-open step and the joints not in the family are kept, the family's joints planned near the base, and
// the calibration is the family's (not `calibration`). source: where the guess came from (text).
struct ThrowGuessOptions {
  int candidates = 64;
  int min_shapes = 2;
  std::uint64_t seed = 1;
  bool calibrate = true;  // false: no calibration, neither the given one nor a family's
};
PrimitiveThrowOptions primitive_throw_options(ForwardModel& model, const Vec3& target, const Limits& limits,
                                              const throwing::EnvelopeFile* envelope,
                                              const throwing::Calibration* calibration,
                                              const ThrowGuessOptions& guess, std::string* source = nullptr,
                                              const std::vector<throwing::ThrowFamily>* families = nullptr);
// The throw for a target with the model's throw families (none: as primitive_throw_options and
// plan_throw_primitive alone): planned from the nearest family's base, result.family saying which. adjust
// changes the options before the plan (lead, evaluations, force); options_out gets them. Throws PlanRefused
// as plan_throw_primitive. (Trying the second nearest family where the nearest's plan misses was measured:
// its calibration was learned elsewhere, and 15 of 20 unseen targets landed within 5 cm instead of 16.)
PrimitiveThrowResult plan_throw_from_families(ForwardModel& model, const Vec3& target, const Limits& limits,
                                              const throwing::EnvelopeFile* envelope,
                                              const throwing::Calibration* calibration,
                                              const ThrowGuessOptions& guess,
                                              const std::vector<throwing::ThrowFamily>& families,
                                              const std::function<void(PrimitiveThrowOptions&)>& adjust,
                                              std::string* source = nullptr,
                                              PrimitiveThrowOptions* options_out = nullptr);
// The objective plan_throw_primitive minimises at a fixed hand-open step (variables: run-up then burst of the
// planned joints; the cost in m^2, not scaled), for tests that compare its gradient with finite differences.
std::unique_ptr<Objective> primitive_throw_objective(ForwardModel& model,
                                                     const PrimitiveThrowOptions& options,
                                                     int hand_open_step);
std::unique_ptr<plan::Plan> to_plan(const PrimitiveThrowResult& r, std::uint64_t model_fingerprint);
std::string to_json(const PrimitiveThrowResult& r);

// ---- CLI -------------------------------------------------------------------------------------------------
// `lancio plan reach --model M --target X,Y,Z [--horizon S | --steps K] --out PLAN [...]` and
// `lancio plan throw ...`: write PLAN (LNCP) and PLAN.json (to_json), print the summary (JSON with --json).
// Exit 0; 1 refused / bad file (message on err, nothing written); 2 bad option.
// A comma-separated list of arm joints ("0,1,2,3") as a mask; throws std::invalid_argument naming option and
// the item that is not a joint 0..6.
robot::PerArmJoint<bool> parse_joint_list(const std::string& text, const std::string& option);
struct CliArgs {
  std::string model_path, out_path, config_path;
  std::string target, algorithm = "lbfgs", joints = "0,1,2,3,4,5,6", ball_offset;
  double horizon_s = -1;
  int steps = -1, knots = -1, max_evaluations = -1;
  double max_seconds = -1, max_palm_speed_m_s = 0.5;
  double beta = -1, max_command_deg_s = -1, model_range_sigma = 2.5, lead_s = robot::kHandOpenLeadS,
         delay_s = robot::kReleaseDelayMeanS, tolerance_m = -1;
  bool force = false, quiet = false, rest_ends = false;
  // throw: the planner ("primitive", the default, or "knots": the thesis's formulation), an envelope
  // (lancio throw envelope's JSON), a guess (a primitive JSON file), and whether to use the model's
  // calibration.
  std::string planner = "primitive", envelope_path, primitive_path;
  bool no_calibration = false;
  std::uint64_t guess_seed = 1;
};
host::ExitCode cli_plan_reach(const CliArgs& a, bool json, std::ostream& out, std::ostream& err);
host::ExitCode cli_plan_throw(const CliArgs& a, bool json, std::ostream& out, std::ostream& err);
// `lancio plan bench --model M`: reach plan wall time for 50/100/200 steps (or --steps) x every algorithm x
// the parametrisations of knots_list ("0,10": per step and 10 knots) over reach_targets, then throw plan time
// at 100 steps over throw_targets (none: no throw rows); a Markdown table on out (JSON with --json). The
// caller supplies the targets (`lancio` passes the experiments' defaults: host/experiment's Table 4.1 and
// floor targets).
struct NamedPoint {
  std::string name;
  Vec3 xyz{};
};
host::ExitCode cli_plan_bench(const CliArgs& a, const std::vector<NamedPoint>& reach_targets,
                              const std::vector<NamedPoint>& throw_targets, const std::string& knots_list,
                              bool json, std::ostream& out, std::ostream& err);

}  // namespace lancio::planner
