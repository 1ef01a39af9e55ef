#pragma once
// lancio::throwing — what every throwing tool shares (host only: allocates, throws):
//   * the throw primitive: the plan family lancio throws with (and babbles throws with): from the setup
//     posture a raised-cosine move to a run-up posture, a pause at rest, a raised-cosine velocity burst of
//     every joint, and a tail at rest; the commands are linear in its 14 parameters (run-up displacement,
//     burst peak);
//   * ballistics: the landing on a horizontal plane from a release point and velocity, with its Jacobian;
//   * the palm's state at any instant of a predicted trajectory (the hand lets go between ticks);
//   * the release-delay distribution of the hand (from the robot description) and its quadrature;
//   * the landing calibration learned from practice throws (stored in the model file's attachment);
//   * the throwing envelope: the measured region of the floor the arm reaches, as a polygon.
//
// Frames and time. World frame, Y up (gravity along -Y), metres. A plan's step k spans [k dt, (k+1) dt); the
// predicted palm Y(k) is the palm at the end of step k, i.e. at time (k+1) dt; the palm at time 0 is the
// setup palm. lancio-rt sends the hand-open command at the start of step h (time h dt); the ball is free
// delay seconds later, with the palm's position and velocity at that instant.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace lancio::plan {
struct Plan;
}  // namespace lancio::plan

namespace lancio::throwing {

using Vec2 = std::array<double, 2>;  // a point of the floor: (X, Z)
using Vec3 = std::array<double, 3>;
using Vec7 = std::array<double, 7>;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

inline constexpr double kGravity = 9.81;  // m/s^2, along -Y

// ---- the throw primitive
// ----------------------------------------------------------------------------------- The burst is a sum of
// raised cosines ("shapes"), each burst_steps long, shape i starting i * burst_steps / 2 after the first: one
// shape is a plain accelerate-peak-brake; more let the velocity profile be shaped (e.g. held, or slowed down
// gently), which is what keeps a landing steady while the hand lets go at an uncertain instant.
struct Primitive {
  Vec7 runup_deg{};                 // joint displacement from the setup posture to the run-up posture
  std::vector<Vec7> burst{Vec7{}};  // per shape, the peak joint velocity (deg/s; its sign its direction)
  int runup_steps = 100;            // raised-cosine move to the run-up posture
  int pause_steps = 15;             // at rest in the run-up posture
  int burst_steps = 30;             // each shape's length
  int tail_steps = 30;              // at rest after the burst (the ball flies; the plan ends)
  int hand_open_step = -1;          // the step whose tick sends the hand-open command (-1: no release)

  int shapes() const { return static_cast<int>(burst.size()); }
  int shape_start(int i) const { return burst_start() + i * (burst_steps / 2); }
  int burst_span() const { return burst_steps + (shapes() - 1) * (burst_steps / 2); }
  int steps() const { return runup_steps + pause_steps + burst_span() + tail_steps; }
  int burst_start() const { return runup_steps + pause_steps; }
  // The plan's commands (steps() x 7, deg/s).
  RowMatrix commands() const;
  // d commands / d parameters: commands(:, j) = runup_basis * runup_deg[j] + sum_i burst_basis(i) *
  // burst[i][j], each steps() long (the same shape for every joint).
  Eigen::VectorXd runup_basis() const;
  Eigen::VectorXd burst_basis(int shape) const;
  // Joint excursion from the setup posture at the end of each step (deg), for the limit checks.
  RowMatrix excursion() const;
};
// Throws std::invalid_argument naming the field for step counts outside their ranges or a plan too long.
void check(const Primitive& p, int max_steps = 1000);
// A primitive as a plan with no model behind it (babbling, the envelope's sweep): its commands, the palm
// "predicted" to stay at `palm` (lancio-rt checks every predicted palm against the zone; without a model
// there is no better guess), and, when it opens the hand, the release step hand_open_step + the default lead.
std::unique_ptr<plan::Plan> bare_plan(const Primitive& p, const Vec3& palm, std::uint32_t dt_us = 10000);
// JSON object (every field by name) and back (throws std::invalid_argument naming the field; checks).
std::string to_json(const Primitive& p);
Primitive primitive_from_json(const std::string& text);

// A random primitive of the family lancio babbles throws with (lancio babble --regime throws) and the planner
// starts from when it has nothing better: a run-up posture within +-runup_deg of the setup posture (the
// wrists a third of it), a burst of 1..max_shapes shapes of burst_steps_min..max steps whose first peaks at
// speed_min..max of each joint's speed limit (random signs; the later ones up to half of it and never past
// the limit where they overlap), the burst's excursion inside the soft limits minus the margins, and, with
// probability release_share, the hand-open at the burst's peak minus the mean release delay.
struct PrimitiveFamily {
  Vec7 setup_deg{}, soft_min_deg{}, soft_max_deg{}, max_velocity_deg_s{};
  double joint_margin_deg = 5, tracking_slack_deg = 2;
  double speed_min = 0.5, speed_max = 1.0;
  double runup_deg = 35;
  int burst_steps_min = 20, burst_steps_max = 50, max_shapes = 3;
  double release_share = 0.5, release_delay_mean_s = 0.37;
  double dt_s = 0.01;
};
// Deterministic in seed (its own 53-bit uniform mapping, no std:: distributions).
Primitive random_primitive(const PrimitiveFamily& family, std::uint64_t seed);

// ---- ballistics -------------------------------------------------------------------------------------------
struct Landing {
  Vec3 point{};  // where the ball centre crosses the plane (Y = plane_y)
  double flight_s = 0;
  bool reaches = true;  // false: the parabola never reaches the plane (it starts below it, going down)
  Eigen::Matrix<double, 3, 6> jacobian = Eigen::Matrix<double, 3, 6>::Zero();  // d point / d (p, v)
};
// The later crossing of Y = plane_y by p + v T - g T^2 / 2 e_Y (the descending branch).
Landing land(const Vec3& p, const Vec3& v, double plane_y, double g = kGravity);

// The palm at time t (s) of a trajectory Y (K x 3, Y(k) at (k+1) dt, the setup palm y0 at time 0) by the
// quadratic through the three samples around t: position, velocity, and the weights of the samples used
// (index -1 is y0), so a cost can push its gradient back onto Y.
struct PalmAt {
  Vec3 p{}, v{};
  std::array<int, 3> index{};        // sample indices (-1: y0)
  std::array<double, 3> wp{}, wv{};  // p = sum wp[i] Y(index[i]), v = sum wv[i] Y(index[i])
};
PalmAt palm_at(const RowMatrix& Y, const Vec3& y0, double t, double dt);

// ---- the hand's release delay -----------------------------------------------------------------------------
// A truncated normal (the thesis: 0.37 +- 0.05 s, at most 0.425 s; lancio-sim's icub hand: sd 0.025 s in
// [0.32, 0.425] s). sd 0 is a fixed delay.
struct ReleaseDelay {
  double mean_s = 0.37, sd_s = 0.025, min_s = 0.32, max_s = 0.425;
  // Nodes (s) and weights (summing to 1) of an n-point quadrature of the distribution (1 node when sd is 0).
  std::vector<std::pair<double, double>> nodes(int n = 9) const;
};
// The release delay as practice throws measured it (lancio throw calibrate: each throw's hand-open to
// ball-free time, where the ball's parabola meets the palm's velocity). Stored in the model file's
// attachment under "throw_release_delay"; the planner weighs a throw's landing over it in place of the
// configuration's [hand] figures, which describe the hand someone expected, not the one the arm has
// (lancio-sim's ideal hand lets go 0.370 s after every command: planned for a 25 ms spread, its far throws
// fell short to spread less).
struct MeasuredReleaseDelay {
  ReleaseDelay delay;       // mean, sample sd, the smallest and largest measured
  int throws = 0;           // practice throws it is measured on
  std::string fitted_with;  // provenance (free text)
};
inline constexpr int kMinReleaseDelayThrows = 10;
// Whether d (s) can be a hand's release delay: finite, in (0, 2] s (else a release misread).
bool plausible_release_delay(double d);
// The distribution of delays_s (s); nullopt with fewer than min_throws. Throws std::invalid_argument when a
// delay is not plausible_release_delay (a measurement gone wrong).
std::optional<MeasuredReleaseDelay> measure_release_delay(const std::vector<double>& delays_s,
                                                          int min_throws = kMinReleaseDelayThrows);
std::string to_json(const MeasuredReleaseDelay& d);
// Throws std::invalid_argument naming the field (mean inside [min, max], sd >= 0, 0 < min, max <= 2 s,
// throws >= 1).
MeasuredReleaseDelay release_delay_from_json(const std::string& text);
// Whether a measured delay differs from `planned` by more than its sampling error and a few milliseconds
// (mean: 5 ms + 3 sd / sqrt(throws); sd: 5 ms + a quarter of the larger sd): a throw planned over `planned`
// weighed a spread (or a timing) the hand does not have.
bool differs(const MeasuredReleaseDelay& measured, const ReleaseDelay& planned);
// "mean 0.370 s, sd 25.0 ms, in [0.320, 0.425] s": the distribution as a person reads it.
std::string describe(const ReleaseDelay& d);

// ---- landing calibration ----------------------------------------------------------------------------------
// A residual learned from practice throws (as TossingBot does): landing = ballistic landing from the model's
// release state + W phi (phi: see CalibrationBasis), fitted by ridge regression on the practice landings'
// misses in X and Z. The model's errors differ across the floor (a throw across the body is not one straight
// ahead), so a calibration keeps its practice throws and, with bandwidth_m > 0, is refitted around each
// target, weighting each practice throw by exp(-d^2 / 2 bandwidth^2), d its landing's distance to the target:
// near a target it learns that region's error, with few throws it falls back to the (ridge-damped) weighted
// mean offset. Stored as JSON in the model file's attachment under "throw_calibration".
struct PracticeThrow {
  Vec3 release_p{}, release_v{};  // the model's release state at the measured release instant
  Vec3 predicted_landing{};       // ballistic from it
  Vec3 landing{};                 // measured
};
// What the residual is a function of. release_state: phi = (p - p_ref, v, 1), the release point and velocity.
// landing: phi = (L_X - ref_X, L_Z - ref_Z, 0, 0, 0, 0, 1), L the model's ballistic landing from (p, v) and
// ref the practice throws' mean L (in p_ref). A planner minimising the corrected miss can move a throw's
// release state along the four directions that leave the landing where it is: with the release_state basis it
// finds states far from every practice throw where the linear correction says "on target" (measured: misses
// of 0.4-0.9 m); with the landing basis the correction depends on the landing alone, which the planner pins
// to the target, so there is nothing to exploit. Calibrations are fitted on the landing basis; release_state
// is read from older model files.
enum class CalibrationBasis { release_state, landing };
struct Calibration {
  Eigen::Matrix<double, 2, 7> w = Eigen::Matrix<double, 2, 7>::Zero();  // rows: X, Z
  CalibrationBasis basis = CalibrationBasis::release_state;
  Vec3 p_ref{};    // the (weighted) mean release point (landing basis: landing) of the practice throws
  int throws = 0;  // practice throws it was fitted on
  double rms_before_m = 0,
         rms_after_m = 0;   // their landing misses before / after (in the fit; local: leave-one-out)
  std::string fitted_with;  // provenance (free text)
  std::vector<PracticeThrow> samples;  // the practice throws (kept for the local refit)
  double bandwidth_m = 0;              // > 0: refit around each target (local())
  double lambda = 1e-3;                // the ridge weight of the fits
  bool empty() const { return throws == 0; }
  bool is_local() const { return bandwidth_m > 0 && !samples.empty(); }
  // The correction (dX, dZ) at a release state, and its Jacobian w.r.t. (p, v).
  Vec2 correction(const Vec3& p, const Vec3& v, Eigen::Matrix<double, 2, 6>* jacobian = nullptr) const;
  // The calibration refitted around a target (itself when not is_local()).
  Calibration local(const Vec3& target) const;
};
// Ridge regression (lambda on W, not on the bias), each throw weighted (empty: all 1). Throws
// std::invalid_argument for no throws.
Calibration fit_calibration(const std::vector<PracticeThrow>& throws, double lambda = 1e-3,
                            const std::vector<double>& weights = {},
                            CalibrationBasis basis = CalibrationBasis::landing);
// fit_calibration, keeping the throws for local(): rms_after_m is the leave-one-out miss of the local refit.
Calibration fit_local_calibration(const std::vector<PracticeThrow>& throws, double bandwidth_m,
                                  double lambda = 1e-3, CalibrationBasis basis = CalibrationBasis::landing);
// Which calibration to keep: the one that predicts practice throws it was not fitted on best. Each
// candidate's leave-one-out miss (each practice throw corrected by the candidate fitted on the others):
// "none" (the model alone), "offset" (the mean miss), "linear" (fit_calibration) and, with bandwidth_m > 0,
// "local" (fit_local_calibration). A calibration that does not beat the model alone on held-out throws is not
// kept: a model's error that is no function of the release state it can learn is better left uncorrected than
// corrected by noise. Throws std::invalid_argument for fewer than 3 practice throws.
struct CalibrationChoice {
  std::string chosen;       // "none" | "offset" | "linear" | "local"
  Calibration calibration;  // empty() for "none"
  double rms_model_m = 0;   // the practice throws' miss by the model alone
  std::vector<std::pair<std::string, double>>
      loo_rms_m;  // every candidate's leave-one-out miss, in the order above
};
CalibrationChoice choose_calibration(const std::vector<PracticeThrow>& throws, double bandwidth_m,
                                     double lambda = 1e-3,
                                     CalibrationBasis basis = CalibrationBasis::landing);
std::string to_json(const Calibration& c);
Calibration calibration_from_json(const std::string& text);  // throws std::invalid_argument naming the field

// ---- the throw family -------------------------------------------------------------------------------------
// The plans a calibration is learned on and used with. Left free, the planner moves every joint's run-up and
// burst and picks the hand-open step and the starting throw per target: neighbouring targets get unrelated
// plans, each exploiting a different error of the model, and the landing misses vary from target to target
// as noise that no calibration can learn (measured: targets 4 cm apart missed by +4 and +36 mm). A family
// fixes what a throw is built on: every throw starts from `base` (planned for `centre`, the middle of its
// part of the practice region), keeps its step counts and hand-open step (and its run-up posture unless
// `runup`), and moves only the burst peaks (and run-up) of `joints`, held near the base by `regularisation`
// (planner.hpp PrimitiveThrowOptions): neighbouring targets get neighbouring plans, the model's miss varies
// smoothly over the floor, and a calibration fitted on practice throws carries over to targets it never saw.
// Stored in the model file's attachment under "throw_family".
constexpr int kMaxHandOpenSearch = 10;  // ThrowFamily::hand_open_search, steps

// What the arm's measured palm path does that the model's does not, learned on a family's practice throws:
// the mean of (measured palm - the model's predicted palm) per plan step, over the steps the family's release
// can fall in. The model gets the palm's position at throwing speed nearly right but its acceleration wrong
// (how the landing moves with the release instant: measured on icub, 2.0 m/s rms off, as much as the arm's
// own 2.0 m/s). The arm repeats a plan to a few millimetres, and a family's plans stay near its base, so the
// family's mean residual holds for its throws: with it the error was 1.0-1.2 m/s, and the landing spread it
// predicts follows the arm's (correlation 0.88-0.90 against 0.52-0.87 for the model alone). The planner adds
// it to the model's path before it computes the release state, so it aims with, and spreads as, the arm's
// path. throw calibrate learns it only with --path-residual on: on ideal it cost hits (56/80 against 68/80;
// its plans expected to miss more at the same predicted spread, for a reason not found).
constexpr int kMaxPathResidualSteps = 64;
struct PathResidual {
  int first_step = 0;        // offset[i] is at plan step first_step + i
  std::vector<Vec3> offset;  // m; at most kMaxPathResidualSteps
  int throws = 0;            // practice throws it is the mean of
  bool empty() const { return offset.empty(); }
  // Y (a plan's predicted palm, row k at step k) with the offsets added where they overlap.
  void add_to(RowMatrix& Y) const;
};
// The plan steps whose palm samples the release of a family's throws can use: the hand-open step base +-
// hand_open_search, plus the delay's [min_s, max_s], plus palm_at's neighbours; clamped to the base's steps.
std::pair<int, int> release_steps(const Primitive& base, int hand_open_search, const ReleaseDelay& delay,
                                  double dt);
// One throw's palm per plan step, as the arm moved (nullopt: not measured) and as the model predicted it.
struct MeasuredPath {
  std::vector<std::optional<Vec3>> measured;
  std::vector<Vec3> model;
};
// The mean of measured - model over the steps [first, last] of paths (a throw whose measured palm misses a
// step of the window is left out). nullopt when fewer than min_throws have the whole window.
std::optional<PathResidual> mean_path_residual(const std::vector<const MeasuredPath*>& paths,
                                               std::pair<int, int> steps, int min_throws = 3);
struct ThrowFamily {
  Primitive base;                                                           // with its hand_open_step (>= 0)
  std::array<bool, 7> joints{true, true, true, true, false, false, false};  // whose burst is planned
  double regularisation = 1e-4;
  bool runup = false;  // also plan the run-up of `joints` (held near the base's as the burst is)
  // The predicted palm is kept this far inside the safety zone (at least; the limits' margin if larger): at
  // throwing speed the real palm strays from the model's by centimetres, and a palm measured outside the zone
  // stops the throw.
  double zone_margin_m = 0.03;
  Vec3 centre{};  // the target the base was planned for
  // The family's throws open the hand at the base's step or up to this many steps (10 ms) either side, the
  // one the planner expects to miss least (0: the base's step). Measured on icub: where the release delay
  // varies, two steps let a throw far from the centre put the release window where its landing moves least.
  int hand_open_search = 0;  // 0 .. kMaxHandOpenSearch
  std::string made_with;     // provenance (free text)
  // The release-delay distribution the base was planned over (none: not recorded, files before it). throw
  // calibrate plans the base again when the delay it measures differs from this one.
  std::optional<ReleaseDelay> base_release_delay;
  // throw calibrate planned the base again after this round (1-based; 0: never): the practice throws of that
  // round and the ones before came from the old base and do not enter this family's fits.
  int planned_after_round = 0;
  // The landing calibration learned on this family's practice throws (none: the model alone did best).
  std::optional<Calibration> calibration;
  // The arm's palm path against the model's on this family's practice throws (none: not learned). The
  // calibration above was fitted with it added: they are used together.
  std::optional<PathResidual> path_residual;
};
// A floor wider than one family's reach gets several, each for the targets nearest its centre (on the floor:
// X and Z). Stored in the model file's attachment under "throw_families" (a JSON array).
// The family whose centre is nearest the target (nullptr for none).
const ThrowFamily* nearest_family(const std::vector<ThrowFamily>& families, const Vec3& target);
std::string to_json(const ThrowFamily& f);
// Throws std::invalid_argument naming the field (the base checked as primitive_from_json does; a base without
// a hand-open step, no planned joint, or a negative regularisation are refused).
ThrowFamily family_from_json(const std::string& text);

// ---- the envelope
// ------------------------------------------------------------------------------------------
struct Envelope {
  std::vector<Vec2> boundary;  // polygon (X, Z) counter-clockwise, not closed
  double plane_y = 0;          // the floor it was measured on
  // Whether a floor point is inside, and its signed distance to the boundary (> 0 inside, m).
  bool contains(const Vec2& x) const;
  double signed_distance(const Vec2& x) const;
};
// The convex hull of points (X, Z), counter-clockwise (Andrew's monotone chain). Fewer than 3 distinct
// points give what there is.
std::vector<Vec2> convex_hull(std::vector<Vec2> points);

// The file `lancio throw envelope` writes (JSON): the boundary, and every throw it ran with where it landed,
// so a planner can start from the throw that landed nearest its target.
struct EnvelopeThrow {
  std::string id;
  Primitive primitive;  // with its hand_open_step
  Vec3 target{};        // what it was planned for
  Vec3 landing{};       // measured
  bool landed = false;
};
struct EnvelopeFile {
  Envelope envelope;
  Vec3 setup_palm{};
  std::string model_fingerprint;  // of the model the throws were planned with
  std::vector<EnvelopeThrow> throws;
  // The landed throw nearest to the floor point x (X, Z), or nullptr.
  const EnvelopeThrow* nearest(const Vec2& x) const;
};
std::string to_json(const EnvelopeFile& e);
// Throws std::invalid_argument naming the file and the field.
EnvelopeFile envelope_from_json(const std::string& text, const std::string& file);
EnvelopeFile read_envelope(const std::string& path);

}  // namespace lancio::throwing
