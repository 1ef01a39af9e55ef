#include "lancio/host/throwing.hpp"

#include "lancio/common/plan.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace lancio::throwing {
namespace {

constexpr double kDt = 0.01;  // s: the plan step (the primitive's excursion is integrated with it)

// Raised cosine over n steps sampled at the step middles: 0.5 (1 - cos(2 pi (i + 0.5) / n)); sums to n / 2.
double raised_cosine(int i, int n) {
  return 0.5 * (1.0 - std::cos(2.0 * std::numbers::pi * (i + 0.5) / n));
}

}  // namespace

// ---- primitive ----
void check(const Primitive& p, int max_steps) {
  auto range = [](const char* field, int v, int lo, int hi) {
    if (v < lo || v > hi)
      throw std::invalid_argument(fmt::format("primitive {}: {} is outside {}..{}", field, v, lo, hi));
  };
  range("runup_steps", p.runup_steps, 10, 500);
  range("pause_steps", p.pause_steps, 0, 200);
  range("burst_steps", p.burst_steps, 4, 200);
  range("burst shapes", p.shapes(), 1, 4);
  range("tail_steps", p.tail_steps, 0, 300);
  if (p.steps() > max_steps)
    throw std::invalid_argument(
        fmt::format("primitive: {} steps, more than a plan holds ({})", p.steps(), max_steps));
  if (p.hand_open_step >= p.steps())
    throw std::invalid_argument(
        fmt::format("primitive hand_open_step: {} is beyond its {} steps", p.hand_open_step, p.steps()));
  for (int j = 0; j < 7; ++j) {
    bool finite = std::isfinite(p.runup_deg[j]);
    for (const Vec7& b : p.burst) finite = finite && std::isfinite(b[j]);
    if (!finite)
      throw std::invalid_argument(fmt::format("primitive: joint {} has a non-finite parameter", j));
  }
}

std::string to_json(const Primitive& p) {
  nlohmann::json j = {{"runup_deg", p.runup_deg},          {"burst_deg_s", p.burst},
                      {"runup_steps", p.runup_steps},      {"pause_steps", p.pause_steps},
                      {"burst_steps", p.burst_steps},      {"tail_steps", p.tail_steps},
                      {"hand_open_step", p.hand_open_step}};
  return j.dump();
}

Primitive primitive_from_json(const std::string& text) {
  Primitive p;
  try {
    const auto j = nlohmann::json::parse(text);
    p.runup_deg = j.at("runup_deg").get<Vec7>();
    p.burst = j.at("burst_deg_s").get<std::vector<Vec7>>();
    p.runup_steps = j.at("runup_steps").get<int>();
    p.pause_steps = j.at("pause_steps").get<int>();
    p.burst_steps = j.at("burst_steps").get<int>();
    p.tail_steps = j.at("tail_steps").get<int>();
    p.hand_open_step = j.value("hand_open_step", -1);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("throw primitive: ") + e.what());
  }
  check(p);
  return p;
}

Eigen::VectorXd Primitive::runup_basis() const {
  Eigen::VectorXd b = Eigen::VectorXd::Zero(steps());
  for (int k = 0; k < runup_steps; ++k) b[k] = 2.0 / (runup_steps * kDt) * raised_cosine(k, runup_steps);
  return b;
}

Eigen::VectorXd Primitive::burst_basis(int shape) const {
  Eigen::VectorXd b = Eigen::VectorXd::Zero(steps());
  for (int i = 0; i < burst_steps; ++i) b[shape_start(shape) + i] = raised_cosine(i, burst_steps);
  return b;
}

RowMatrix Primitive::commands() const {
  const Eigen::VectorXd r = runup_basis();
  RowMatrix u(steps(), 7);
  for (int j = 0; j < 7; ++j) u.col(j) = r * runup_deg[j];
  for (int i = 0; i < shapes(); ++i) {
    const Eigen::VectorXd b = burst_basis(i);
    for (int j = 0; j < 7; ++j) u.col(j) += b * burst[static_cast<std::size_t>(i)][j];
  }
  return u;
}

RowMatrix Primitive::excursion() const {
  const RowMatrix u = commands();
  RowMatrix q(u.rows(), 7);
  Eigen::Matrix<double, 1, 7> sum = Eigen::Matrix<double, 1, 7>::Zero();
  for (Eigen::Index k = 0; k < u.rows(); ++k) {
    sum += u.row(k) * kDt;
    q.row(k) = sum;
  }
  return q;
}

// ---- the random family ----
namespace {
double uniform(std::uint64_t& state, double lo, double hi) {
  // splitmix64: the same numbers on every platform.
  state += 0x9e3779b97f4a7c15ull;
  std::uint64_t z = state;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return lo + (hi - lo) * static_cast<double>(z >> 11) * 0x1.0p-53;
}
int uniform_int(std::uint64_t& state, int lo, int hi) {  // [lo, hi]
  return std::min(hi, lo + static_cast<int>(std::floor(uniform(state, 0.0, 1.0) * (hi - lo + 1))));
}
}  // namespace

Primitive random_primitive(const PrimitiveFamily& c, std::uint64_t seed) {
  std::uint64_t st = seed;
  Primitive p;
  p.runup_steps = uniform_int(st, 80, 120);
  p.pause_steps = uniform_int(st, 10, 25);
  p.burst_steps = uniform_int(st, c.burst_steps_min, std::max(c.burst_steps_min, c.burst_steps_max));
  p.tail_steps = 30;
  const int shapes = uniform_int(st, 1, std::max(1, c.max_shapes));
  p.burst.assign(static_cast<std::size_t>(shapes), Vec7{});
  for (std::size_t j = 0; j < 7; ++j) {
    const double lo = c.soft_min_deg[j] + c.joint_margin_deg + c.tracking_slack_deg;
    const double hi = c.soft_max_deg[j] - c.joint_margin_deg - c.tracking_slack_deg;
    const double reach = j < 4 ? c.runup_deg : c.runup_deg / 3;
    const double q_runup = std::clamp(c.setup_deg[j] + uniform(st, -reach, reach), lo, hi);
    p.runup_deg[j] = q_runup - c.setup_deg[j];
    const double vmax = c.max_velocity_deg_s[j];
    const double a0 = (uniform(st, 0, 1) < 0.5 ? -1 : 1) * uniform(st, c.speed_min, c.speed_max) * vmax;
    p.burst[0][j] = a0;
    for (int i = 1; i < shapes; ++i)
      p.burst[static_cast<std::size_t>(i)][j] = uniform(st, -0.5, 0.5) * std::abs(a0);
    // Where two shapes overlap their sum stays within the speed limit.
    for (std::size_t i = 1; i < p.burst.size(); ++i) {
      const double prev = std::abs(p.burst[i - 1][j]), cur = std::abs(p.burst[i][j]);
      if (prev + cur > vmax && cur > 0) p.burst[i][j] *= std::max(0.0, vmax - prev) / cur;
    }
    // The burst's excursion (a shape moves the joint by peak x duration / 2) inside the limits: the other
    // direction if it has room, else smaller.
    double e = 0;
    for (const auto& b : p.burst) e += b[j] * p.burst_steps * c.dt_s / 2;
    if (q_runup + e > hi || q_runup + e < lo) {
      for (auto& b : p.burst) b[j] = -b[j];
      e = -e;
    }
    if (q_runup + e > hi || q_runup + e < lo) {
      const double room = e > 0 ? hi - q_runup : q_runup - lo;
      const double k = std::abs(e) > 1e-12 ? std::max(0.0, room) / std::abs(e) : 0.0;
      for (auto& b : p.burst) b[j] *= k;
    }
  }
  if (uniform(st, 0, 1) < c.release_share)
    p.hand_open_step = std::max(0, p.burst_start() + p.burst_span() / 2 -
                                       static_cast<int>(std::lround(c.release_delay_mean_s / c.dt_s)));
  return p;
}

// ---- ballistics ----
Landing land(const Vec3& p, const Vec3& v, double plane_y, double g) {
  Landing l;
  const double dy = p[1] - plane_y;
  const double disc = v[1] * v[1] + 2.0 * g * dy;
  double t = 0, dt_dpy = 0, dt_dvy = 0;
  if (disc > 1e-12) {
    const double s = std::sqrt(disc);
    t = (v[1] + s) / g;
    dt_dpy = 1.0 / s;
    dt_dvy = (1.0 + v[1] / s) / g;
    if (t < 0) {  // it starts below the plane going down: no crossing ahead
      l.reaches = false;
      t = 0;
      dt_dpy = dt_dvy = 0;
    }
  } else {  // the apex is below the plane: take the apex
    l.reaches = false;
    t = std::max(0.0, v[1] / g);
    dt_dvy = v[1] > 0 ? 1.0 / g : 0.0;
  }
  l.flight_s = t;
  l.point = {p[0] + v[0] * t, l.reaches ? plane_y : p[1] + v[1] * t - 0.5 * g * t * t, p[2] + v[2] * t};
  for (int a : {0, 2}) {
    l.jacobian(a, a) = 1.0;    // d/dp_a
    l.jacobian(a, 3 + a) = t;  // d/dv_a
    l.jacobian(a, 1) = v[a] * dt_dpy;
    l.jacobian(a, 4) = v[a] * dt_dvy;
  }
  if (!l.reaches) {
    l.jacobian(1, 1) = 1.0;
    l.jacobian(1, 4) = t;
  }
  return l;
}

PalmAt palm_at(const RowMatrix& Y, const Vec3& y0, double t, double dt) {
  const auto K = static_cast<int>(Y.rows());
  if (K < 2) throw std::invalid_argument("palm_at: a trajectory of at least 2 steps is needed");
  const double c = t / dt - 1.0;  // Y(c) is the palm at time t
  const int centre = std::clamp(static_cast<int>(std::lround(c)), 0, K - 2);
  const double s = c - centre;
  PalmAt out;
  out.index = {centre - 1, centre, centre + 1};
  out.wp = {0.5 * s * (s - 1.0), (1.0 - s) * (1.0 + s), 0.5 * s * (s + 1.0)};
  out.wv = {(s - 0.5) / dt, -2.0 * s / dt, (s + 0.5) / dt};
  for (int a = 0; a < 3; ++a) {
    double p = 0, v = 0;
    for (int i = 0; i < 3; ++i) {
      const double y = out.index[i] < 0 ? y0[a] : Y(out.index[i], a);
      p += out.wp[i] * y;
      v += out.wv[i] * y;
    }
    out.p[a] = p;
    out.v[a] = v;
  }
  return out;
}

// ---- release delay ----
std::vector<std::pair<double, double>> ReleaseDelay::nodes(int n) const {
  if (!(sd_s > 0) || n <= 1 || !(max_s > min_s)) return {{std::clamp(mean_s, min_s, max_s), 1.0}};
  std::vector<std::pair<double, double>> out;
  double sum = 0;
  const double h = (max_s - min_s) / n;
  for (int i = 0; i < n; ++i) {
    const double x = min_s + (i + 0.5) * h;
    const double z = (x - mean_s) / sd_s;
    const double w = std::exp(-0.5 * z * z);
    out.emplace_back(x, w);
    sum += w;
  }
  for (auto& [x, w] : out) w /= sum;
  return out;
}

bool plausible_release_delay(double d) {
  return std::isfinite(d) && d > 0 && d <= 2.0;
}

namespace {
// A stored delay distribution that is one (what: the field, for the message).
void check_release_delay(const ReleaseDelay& r, const char* what) {
  if (!std::isfinite(r.mean_s) || !std::isfinite(r.sd_s) || !std::isfinite(r.min_s) ||
      !std::isfinite(r.max_s))
    throw std::invalid_argument(fmt::format("{}: not finite", what));
  if (!plausible_release_delay(r.min_s) || !plausible_release_delay(r.max_s) || !(r.min_s <= r.max_s))
    throw std::invalid_argument(
        fmt::format("{} min_s {} / max_s {}: expected 0 < min_s <= max_s <= 2 s", what, r.min_s, r.max_s));
  if (!(r.mean_s >= r.min_s && r.mean_s <= r.max_s))
    throw std::invalid_argument(
        fmt::format("{} mean_s {}: outside [min_s, max_s] = [{}, {}]", what, r.mean_s, r.min_s, r.max_s));
  if (!(r.sd_s >= 0)) throw std::invalid_argument(fmt::format("{} sd_s {}: negative", what, r.sd_s));
}
nlohmann::json delay_json(const ReleaseDelay& d) {
  return {{"mean_s", d.mean_s}, {"sd_s", d.sd_s}, {"min_s", d.min_s}, {"max_s", d.max_s}};
}
ReleaseDelay delay_of(const nlohmann::json& j) {
  return {j.at("mean_s").get<double>(), j.at("sd_s").get<double>(), j.at("min_s").get<double>(),
          j.at("max_s").get<double>()};
}
}  // namespace

std::optional<MeasuredReleaseDelay> measure_release_delay(const std::vector<double>& delays_s,
                                                          int min_throws) {
  for (double d : delays_s)
    if (!plausible_release_delay(d))
      throw std::invalid_argument(
          fmt::format("release delay {} s: not a measured delay (0 < delay <= 2 s)", d));
  if (delays_s.empty() || static_cast<int>(delays_s.size()) < min_throws) return std::nullopt;
  MeasuredReleaseDelay m;
  const double n = static_cast<double>(delays_s.size());
  double mean = 0;
  for (double d : delays_s) mean += d / n;
  double ss = 0;
  for (double d : delays_s) ss += (d - mean) * (d - mean);
  const auto [lo, hi] = std::minmax_element(delays_s.begin(), delays_s.end());
  m.delay.min_s = *lo;
  m.delay.max_s = *hi;
  // Rounding must not put the mean outside the range (a stored one is checked against it), nor give equal
  // delays a spread.
  m.delay.mean_s = std::clamp(mean, *lo, *hi);
  m.delay.sd_s = *hi > *lo ? std::sqrt(ss / (n - 1)) : 0.0;
  m.throws = static_cast<int>(delays_s.size());
  return m;
}

std::string to_json(const MeasuredReleaseDelay& d) {
  nlohmann::json j = delay_json(d.delay);
  j["throws"] = d.throws;
  j["fitted_with"] = d.fitted_with;
  return j.dump();
}

MeasuredReleaseDelay release_delay_from_json(const std::string& text) {
  MeasuredReleaseDelay d;
  try {
    const auto j = nlohmann::json::parse(text);
    d.delay = delay_of(j);
    d.throws = j.at("throws").get<int>();
    d.fitted_with = j.value("fitted_with", std::string());
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("throw release delay: ") + e.what());
  }
  check_release_delay(d.delay, "throw release delay");
  if (d.throws < 1)
    throw std::invalid_argument(fmt::format("throw release delay throws {}: expected >= 1", d.throws));
  return d;
}

bool differs(const MeasuredReleaseDelay& measured, const ReleaseDelay& planned) {
  const ReleaseDelay& m = measured.delay;
  const double n = std::max(1, measured.throws);
  return std::abs(m.mean_s - planned.mean_s) > 0.005 + 3 * m.sd_s / std::sqrt(n) ||
         std::abs(m.sd_s - planned.sd_s) > 0.005 + 0.25 * std::max(m.sd_s, planned.sd_s);
}

std::string describe(const ReleaseDelay& d) {
  return fmt::format("mean {:.3f} s, sd {:.1f} ms, in [{:.3f}, {:.3f}] s", d.mean_s, d.sd_s * 1e3, d.min_s,
                     d.max_s);
}

// ---- calibration ----
namespace {
constexpr const char* kSampleColumns = "release_p XYZ, release_v XYZ, predicted_landing XYZ, landing XYZ";
// The features of a practice throw (its model release state, or the landing it implies) about ref.
Eigen::Matrix<double, 7, 1> features(CalibrationBasis basis, const PracticeThrow& t, const Vec3& ref) {
  Eigen::Matrix<double, 7, 1> phi;
  if (basis == CalibrationBasis::landing)
    phi << t.predicted_landing[0] - ref[0], t.predicted_landing[2] - ref[2], 0, 0, 0, 0, 1.0;
  else
    phi << t.release_p[0] - ref[0], t.release_p[1] - ref[1], t.release_p[2] - ref[2], t.release_v[0],
        t.release_v[1], t.release_v[2], 1.0;
  return phi;
}
}  // namespace

Vec2 Calibration::correction(const Vec3& p, const Vec3& v, Eigen::Matrix<double, 2, 6>* jacobian) const {
  Eigen::Matrix<double, 7, 1> phi;
  if (basis == CalibrationBasis::landing) {
    const Landing l = land(p, v, p_ref[1]);  // p_ref is a landing, on the practice throws' plane
    phi << l.point[0] - p_ref[0], l.point[2] - p_ref[2], 0, 0, 0, 0, 1.0;
    if (jacobian) *jacobian = w.col(0) * l.jacobian.row(0) + w.col(1) * l.jacobian.row(2);
  } else {
    phi << p[0] - p_ref[0], p[1] - p_ref[1], p[2] - p_ref[2], v[0], v[1], v[2], 1.0;
    if (jacobian) *jacobian = w.leftCols<6>();
  }
  const Eigen::Vector2d c = w * phi;
  return {c[0], c[1]};
}

Calibration fit_calibration(const std::vector<PracticeThrow>& throws, double lambda,
                            const std::vector<double>& weights, CalibrationBasis basis) {
  if (throws.empty()) throw std::invalid_argument("fit_calibration: no practice throws");
  if (!weights.empty() && weights.size() != throws.size())
    throw std::invalid_argument("fit_calibration: one weight per throw");
  const auto n = static_cast<Eigen::Index>(throws.size());
  Eigen::VectorXd wt = Eigen::VectorXd::Ones(n);
  for (Eigen::Index i = 0; i < n && !weights.empty(); ++i)
    wt[i] = std::max(0.0, weights[static_cast<std::size_t>(i)]);
  const double total = wt.sum();
  if (!(total > 0)) throw std::invalid_argument("fit_calibration: every weight is 0");
  Calibration c;
  c.lambda = lambda;
  c.basis = basis;
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& t = throws[static_cast<std::size_t>(i)];
    const Vec3& at = basis == CalibrationBasis::landing ? t.predicted_landing : t.release_p;
    for (int a = 0; a < 3; ++a) c.p_ref[a] += wt[i] * at[a] / total;
  }
  Eigen::MatrixXd phi(n, 7);
  Eigen::MatrixXd r(n, 2);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& t = throws[static_cast<std::size_t>(i)];
    phi.row(i) = features(basis, t, c.p_ref).transpose();
    r(i, 0) = t.landing[0] - t.predicted_landing[0];
    r(i, 1) = t.landing[2] - t.predicted_landing[2];
  }
  // Standardise the six state features so one lambda suits metres and metres per second alike.
  Eigen::Matrix<double, 7, 1> scale = Eigen::Matrix<double, 7, 1>::Ones();
  for (int f = 0; f < 6; ++f) {
    const double mean = wt.dot(phi.col(f)) / total;
    const double sd = std::sqrt(wt.dot((phi.col(f).array() - mean).square().matrix()) / total);
    scale[f] = sd > 1e-9 ? sd : 1.0;
  }
  const Eigen::MatrixXd z = phi * scale.cwiseInverse().asDiagonal();
  Eigen::MatrixXd a = z.transpose() * wt.asDiagonal() * z;
  for (int f = 0; f < 6; ++f) a(f, f) += lambda * total;
  a(6, 6) += 1e-12;
  const Eigen::MatrixXd coef = a.ldlt().solve(z.transpose() * wt.asDiagonal() * r);  // 7 x 2, standardised
  c.w = (scale.cwiseInverse().asDiagonal() * coef).transpose();
  c.throws = static_cast<int>(n);
  double before = 0, after = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    before += wt[i] * r.row(i).squaredNorm();
    after += wt[i] * (r.row(i) - (c.w * phi.row(i).transpose()).transpose()).squaredNorm();
  }
  c.rms_before_m = std::sqrt(before / total);
  c.rms_after_m = std::sqrt(after / total);
  return c;
}

namespace {
std::vector<double> local_weights(const std::vector<PracticeThrow>& throws, const Vec3& target,
                                  double bandwidth) {
  std::vector<double> w;
  for (const auto& t : throws) {
    const double d2 = (t.landing[0] - target[0]) * (t.landing[0] - target[0]) +
                      (t.landing[2] - target[2]) * (t.landing[2] - target[2]);
    w.push_back(std::exp(-d2 / (2 * bandwidth * bandwidth)) +
                1e-6);  // never all 0: far from every throw, the mean
  }
  return w;
}
}  // namespace

Calibration Calibration::local(const Vec3& target) const {
  if (!is_local()) return *this;
  Calibration c = fit_calibration(samples, lambda, local_weights(samples, target, bandwidth_m), basis);
  c.fitted_with = fitted_with;
  c.rms_before_m = rms_before_m;
  c.rms_after_m = rms_after_m;
  return c;
}

namespace {
double miss2(const PracticeThrow& t, const Vec2& corr) {
  const double ex = t.landing[0] - t.predicted_landing[0] - corr[0],
               ez = t.landing[2] - t.predicted_landing[2] - corr[1];
  return ex * ex + ez * ez;
}
// The rms miss of each practice throw corrected by `fit(others, held_out)`, a calibration fitted without it.
template <typename Fit>
double leave_one_out_rms(const std::vector<PracticeThrow>& throws, Fit fit) {
  double sum = 0;
  for (std::size_t i = 0; i < throws.size(); ++i) {
    std::vector<PracticeThrow> others = throws;
    others.erase(others.begin() + static_cast<std::ptrdiff_t>(i));
    const PracticeThrow& t = throws[i];
    sum += miss2(t, fit(others, t).correction(t.release_p, t.release_v));
  }
  return std::sqrt(sum / static_cast<double>(throws.size()));
}
}  // namespace

Calibration fit_local_calibration(const std::vector<PracticeThrow>& throws, double bandwidth_m, double lambda,
                                  CalibrationBasis basis) {
  Calibration c = fit_calibration(throws, lambda, {}, basis);
  c.samples = throws;
  c.bandwidth_m = bandwidth_m;
  // Leave one out: each practice throw corrected by the local fit of the others around its own landing.
  if (throws.size() > 1) {
    double before = 0;
    for (const auto& t : throws) before += miss2(t, {0, 0});
    c.rms_before_m = std::sqrt(before / static_cast<double>(throws.size()));
    c.rms_after_m =
        leave_one_out_rms(throws, [&](const std::vector<PracticeThrow>& others, const PracticeThrow& t) {
          return fit_calibration(others, lambda, local_weights(others, t.landing, bandwidth_m), basis);
        });
  }
  return c;
}

CalibrationChoice choose_calibration(const std::vector<PracticeThrow>& throws, double bandwidth_m,
                                     double lambda, CalibrationBasis basis) {
  if (throws.size() < 3) throw std::invalid_argument("choose_calibration: fewer than 3 practice throws");
  const double n = static_cast<double>(throws.size());
  // Leave one out of a global fit with ridge weight `lam` (a huge one leaves the bias only: the mean miss).
  auto loo_global = [&](double lam) {
    return leave_one_out_rms(throws, [&](const std::vector<PracticeThrow>& others, const PracticeThrow&) {
      return fit_calibration(others, lam, {}, basis);
    });
  };
  constexpr double kOffsetOnly = 1e12;
  CalibrationChoice out;
  double none = 0;
  for (const auto& t : throws) none += miss2(t, {0, 0});
  out.rms_model_m = std::sqrt(none / n);
  out.loo_rms_m.emplace_back("none", out.rms_model_m);
  out.loo_rms_m.emplace_back("offset", loo_global(kOffsetOnly));
  out.loo_rms_m.emplace_back("linear", loo_global(lambda));
  std::optional<Calibration> local;
  if (bandwidth_m > 0) {
    local = fit_local_calibration(throws, bandwidth_m, lambda, basis);
    out.loo_rms_m.emplace_back("local", local->rms_after_m);
  }
  const auto best = std::min_element(out.loo_rms_m.begin(), out.loo_rms_m.end(),
                                     [](const auto& a, const auto& b) { return a.second < b.second; });
  out.chosen = best->first;
  if (out.chosen == "offset") out.calibration = fit_calibration(throws, kOffsetOnly, {}, basis);
  if (out.chosen == "linear") out.calibration = fit_calibration(throws, lambda, {}, basis);
  if (out.chosen == "local") out.calibration = *local;
  // What the stored calibration reports: the model alone and the held-out miss of the choice.
  out.calibration.rms_before_m = out.rms_model_m;
  out.calibration.rms_after_m = best->second;
  return out;
}

std::string to_json(const Calibration& c) {
  nlohmann::json j;
  for (int r = 0; r < 2; ++r) {
    std::vector<double> row(7);
    for (int f = 0; f < 7; ++f) row[static_cast<std::size_t>(f)] = c.w(r, f);
    j["w"].push_back(row);
  }
  j["p_ref"] = c.p_ref;
  j["throws"] = c.throws;
  j["rms_before_m"] = c.rms_before_m;
  j["rms_after_m"] = c.rms_after_m;
  j["fitted_with"] = c.fitted_with;
  const bool landing = c.basis == CalibrationBasis::landing;
  j["basis"] = landing ? "landing" : "release_state";
  j["features"] =
      landing ? "landing (X, Z) += w * (L_X - p_ref_X, L_Z - p_ref_Z, 0, 0, 0, 0, 1), L the model's landing"
              : "landing (X, Z) += w * (p - p_ref, v, 1)";
  j["bandwidth_m"] = c.bandwidth_m;
  j["lambda"] = c.lambda;
  // The samples rounded to 10 um (um/s), far below what a landing is measured to: written with every
  // digit, 200 practice throws alone filled the model file's 64 KiB attachment.
  auto r5 = [](double x) { return std::round(x * 1e5) / 1e5; };
  // One row per sample, in kSampleColumns' order (older files: one object per sample, read too).
  j["sample_columns"] = kSampleColumns;
  j["samples"] = nlohmann::json::array();
  for (const auto& t : c.samples) {
    nlohmann::json row = nlohmann::json::array();
    for (const Vec3* v : {&t.release_p, &t.release_v, &t.predicted_landing, &t.landing})
      for (double x : *v) row.push_back(r5(x));
    j["samples"].push_back(std::move(row));
  }
  return j.dump();
}

Calibration calibration_from_json(const std::string& text) {
  Calibration c;
  try {
    const auto j = nlohmann::json::parse(text);
    const auto& w = j.at("w");
    if (!w.is_array() || w.size() != 2) throw std::invalid_argument("throw calibration w: expected 2 rows");
    for (int r = 0; r < 2; ++r) {
      const auto& row = w.at(static_cast<std::size_t>(r));
      if (!row.is_array() || row.size() != 7)
        throw std::invalid_argument("throw calibration w: expected 7 columns");
      for (int f = 0; f < 7; ++f) {
        c.w(r, f) = row.at(static_cast<std::size_t>(f)).get<double>();
        if (!std::isfinite(c.w(r, f))) throw std::invalid_argument("throw calibration w: not finite");
      }
    }
    c.p_ref = j.at("p_ref").get<Vec3>();
    const std::string basis = j.value("basis", std::string("release_state"));  // older files: release_state
    if (basis != "landing" && basis != "release_state")
      throw std::invalid_argument("throw calibration basis: \"" + basis +
                                  "\" is not landing or release_state");
    c.basis = basis == "landing" ? CalibrationBasis::landing : CalibrationBasis::release_state;
    c.throws = j.at("throws").get<int>();
    c.rms_before_m = j.value("rms_before_m", 0.0);
    c.rms_after_m = j.value("rms_after_m", 0.0);
    c.fitted_with = j.value("fitted_with", std::string());
    c.bandwidth_m = j.value("bandwidth_m", 0.0);
    c.lambda = j.value("lambda", 1e-3);
    if (!(c.bandwidth_m >= 0) || !(c.lambda >= 0))
      throw std::invalid_argument("throw calibration: bandwidth_m and lambda must be >= 0");
    if (j.contains("samples"))
      for (const auto& t : j.at("samples")) {
        PracticeThrow p;
        if (t.is_array()) {  // a row in kSampleColumns' order
          if (t.size() != 12)
            throw std::invalid_argument("throw calibration samples: expected rows of 12 numbers (" +
                                        std::string(kSampleColumns) + ")");
          std::size_t k = 0;
          for (Vec3* v : {&p.release_p, &p.release_v, &p.predicted_landing, &p.landing})
            for (double& x : *v) x = t.at(k++).get<double>();
        } else {  // older files: an object per sample
          p = PracticeThrow{t.at("release_p").get<Vec3>(), t.at("release_v").get<Vec3>(),
                            t.at("predicted_landing").get<Vec3>(), t.at("landing").get<Vec3>()};
        }
        for (const Vec3* v : {&p.release_p, &p.release_v, &p.predicted_landing, &p.landing})
          for (double x : *v)
            if (!std::isfinite(x)) throw std::invalid_argument("throw calibration samples: not finite");
        c.samples.push_back(p);
      }
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("throw calibration: ") + e.what());
  }
  if (c.throws < 1) throw std::invalid_argument("throw calibration throws: must be >= 1");
  return c;
}

// ---- throw family ----
void PathResidual::add_to(RowMatrix& Y) const {
  for (std::size_t i = 0; i < offset.size(); ++i) {
    const Eigen::Index k = first_step + static_cast<Eigen::Index>(i);
    if (k < 0 || k >= Y.rows()) continue;
    for (int a = 0; a < 3; ++a) Y(k, a) += offset[i][static_cast<std::size_t>(a)];
  }
}

std::pair<int, int> release_steps(const Primitive& base, int hand_open_search, const ReleaseDelay& delay,
                                  double dt) {
  const int h = std::max(0, base.hand_open_step);
  // palm_at(t) uses the samples of steps floor(t / dt) - 2 .. floor(t / dt) (and the next one's at the edge).
  const int first = std::max(0, h - hand_open_search + static_cast<int>(std::floor(delay.min_s / dt)) - 3);
  const int last =
      std::min(base.steps() - 1, h + hand_open_search + static_cast<int>(std::ceil(delay.max_s / dt)) + 2);
  return {first, std::max(first, std::min(last, first + kMaxPathResidualSteps - 1))};
}

std::optional<PathResidual> mean_path_residual(const std::vector<const MeasuredPath*>& paths,
                                               std::pair<int, int> steps, int min_throws) {
  const auto [first, last] = steps;
  PathResidual r;
  r.first_step = first;
  r.offset.assign(static_cast<std::size_t>(last - first + 1), Vec3{});
  for (const MeasuredPath* path : paths) {
    const auto& [measured, model] = *path;
    const auto covers = [&](int k) {
      const auto i = static_cast<std::size_t>(k);
      return i < measured.size() && i < model.size() && measured[i].has_value();
    };
    bool whole = true;
    for (int k = first; k <= last && whole; ++k) whole = covers(k);
    if (!whole) continue;
    for (int k = first; k <= last; ++k)
      for (std::size_t a = 0; a < 3; ++a)
        r.offset[static_cast<std::size_t>(k - first)][a] +=
            (*measured[static_cast<std::size_t>(k)])[a] - model[static_cast<std::size_t>(k)][a];
    ++r.throws;
  }
  if (r.throws < std::max(1, min_throws)) return std::nullopt;
  for (Vec3& o : r.offset)
    for (double& v : o) v /= r.throws;
  return r;
}

std::string to_json(const ThrowFamily& f) {
  nlohmann::json j = {{"base", nlohmann::json::parse(to_json(f.base))},
                      {"joints", f.joints},
                      {"regularisation", f.regularisation},
                      {"runup", f.runup},
                      {"zone_margin_m", f.zone_margin_m},
                      {"centre", f.centre},
                      {"hand_open_search", f.hand_open_search},
                      {"made_with", f.made_with}};
  j["base_release_delay"] =
      f.base_release_delay ? delay_json(*f.base_release_delay) : nlohmann::json(nullptr);
  j["planned_after_round"] = f.planned_after_round;
  j["calibration"] = f.calibration ? nlohmann::json::parse(to_json(*f.calibration)) : nlohmann::json(nullptr);
  if (f.path_residual) {
    // To 10 um, as the calibration's samples: the arm repeats a plan to about a millimetre.
    nlohmann::json rows = nlohmann::json::array();
    for (const Vec3& o : f.path_residual->offset)
      rows.push_back(
          {std::round(o[0] * 1e5) / 1e5, std::round(o[1] * 1e5) / 1e5, std::round(o[2] * 1e5) / 1e5});
    j["path_residual"] = {
        {"first_step", f.path_residual->first_step}, {"throws", f.path_residual->throws}, {"offset_m", rows}};
  } else {
    j["path_residual"] = nullptr;
  }
  return j.dump();
}

const ThrowFamily* nearest_family(const std::vector<ThrowFamily>& families, const Vec3& target) {
  const ThrowFamily* best = nullptr;
  double d = std::numeric_limits<double>::infinity();
  for (const ThrowFamily& f : families) {
    const double e = std::hypot(f.centre[0] - target[0], f.centre[2] - target[2]);
    if (e < d) d = e, best = &f;
  }
  return best;
}

ThrowFamily family_from_json(const std::string& text) {
  ThrowFamily f;
  try {
    const auto j = nlohmann::json::parse(text);
    f.base = primitive_from_json(j.at("base").dump());
    f.joints = j.at("joints").get<std::array<bool, 7>>();
    f.regularisation = j.at("regularisation").get<double>();
    f.runup = j.value("runup", false);
    f.zone_margin_m = j.value("zone_margin_m", 0.03);
    f.centre = j.at("centre").get<Vec3>();
    f.hand_open_search = j.value("hand_open_search", 0);  // files before it: the base's step only
    f.made_with = j.value("made_with", std::string());
    if (j.contains("calibration") && !j.at("calibration").is_null())
      f.calibration = calibration_from_json(j.at("calibration").dump());
    f.planned_after_round = j.value("planned_after_round", 0);
    if (j.contains("base_release_delay") && !j.at("base_release_delay").is_null()) {  // older files: unknown
      f.base_release_delay = delay_of(j.at("base_release_delay"));
      check_release_delay(*f.base_release_delay, "base_release_delay");
    }
    if (j.contains("path_residual") && !j.at("path_residual").is_null()) {  // files before it: none
      const auto& r = j.at("path_residual");
      PathResidual pr;
      pr.first_step = r.at("first_step").get<int>();
      pr.throws = r.at("throws").get<int>();
      pr.offset = r.at("offset_m").get<std::vector<Vec3>>();
      if (pr.first_step < 0 || pr.first_step >= f.base.steps())
        throw std::invalid_argument(
            fmt::format("path_residual first_step: {} is outside the base's 0..{} steps", pr.first_step,
                        f.base.steps() - 1));
      if (pr.offset.empty() || pr.offset.size() > static_cast<std::size_t>(kMaxPathResidualSteps))
        throw std::invalid_argument(fmt::format("path_residual offset_m: {} rows, must be 1..{}",
                                                pr.offset.size(), kMaxPathResidualSteps));
      if (pr.throws < 1) throw std::invalid_argument("path_residual throws: must be at least 1");
      for (const Vec3& o : pr.offset)
        for (double v : o)
          if (!std::isfinite(v) || std::abs(v) > 1.0)
            throw std::invalid_argument("path_residual offset_m: an offset is not finite or beyond 1 m");
      f.path_residual = std::move(pr);
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(std::string("throw family: ") + e.what());
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("throw family: ") + e.what());
  }
  if (f.base.hand_open_step < 0)
    throw std::invalid_argument("throw family base: no hand_open_step (a family's throws release)");
  if (std::none_of(f.joints.begin(), f.joints.end(), [](bool b) { return b; }))
    throw std::invalid_argument("throw family joints: no joint is planned");
  if (!(f.zone_margin_m >= 0) || !std::isfinite(f.zone_margin_m))
    throw std::invalid_argument("throw family zone_margin_m: must be a finite number >= 0");
  if (!(f.regularisation >= 0) || !std::isfinite(f.regularisation))
    throw std::invalid_argument("throw family regularisation: must be a finite number >= 0");
  for (double v : f.centre)
    if (!std::isfinite(v)) throw std::invalid_argument("throw family centre: not finite");
  if (f.planned_after_round < 0)
    throw std::invalid_argument("throw family planned_after_round: must be >= 0");
  if (f.hand_open_search < 0 || f.hand_open_search > kMaxHandOpenSearch)
    throw std::invalid_argument(
        fmt::format("throw family hand_open_search: must be 0..{} steps", kMaxHandOpenSearch));
  return f;
}

// ---- envelope ----
namespace {
double cross(const Vec2& o, const Vec2& a, const Vec2& b) {
  return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}
double segment_distance(const Vec2& p, const Vec2& a, const Vec2& b) {
  const double dx = b[0] - a[0], dz = b[1] - a[1];
  const double len2 = dx * dx + dz * dz;
  const double t = len2 > 0 ? std::clamp(((p[0] - a[0]) * dx + (p[1] - a[1]) * dz) / len2, 0.0, 1.0) : 0.0;
  return std::hypot(p[0] - (a[0] + t * dx), p[1] - (a[1] + t * dz));
}
}  // namespace

std::vector<Vec2> convex_hull(std::vector<Vec2> pts) {
  std::sort(pts.begin(), pts.end());
  pts.erase(std::unique(pts.begin(), pts.end()), pts.end());
  if (pts.size() < 3) return pts;
  std::vector<Vec2> h(2 * pts.size());
  std::size_t k = 0;
  for (const auto& p : pts) {
    while (k >= 2 && cross(h[k - 2], h[k - 1], p) <= 0) --k;
    h[k++] = p;
  }
  for (std::size_t i = pts.size() - 1, t = k + 1; i-- > 0;) {
    while (k >= t && cross(h[k - 2], h[k - 1], pts[i]) <= 0) --k;
    h[k++] = pts[i];
  }
  h.resize(k - 1);
  return h;
}

bool Envelope::contains(const Vec2& x) const {
  if (boundary.size() < 3) return false;
  bool inside = false;
  for (std::size_t i = 0, j = boundary.size() - 1; i < boundary.size(); j = i++) {
    const Vec2& a = boundary[i];
    const Vec2& b = boundary[j];
    if ((a[1] > x[1]) != (b[1] > x[1]) && x[0] < (b[0] - a[0]) * (x[1] - a[1]) / (b[1] - a[1]) + a[0])
      inside = !inside;
  }
  return inside;
}

double Envelope::signed_distance(const Vec2& x) const {
  if (boundary.empty()) return -1e9;
  double d = 1e300;
  for (std::size_t i = 0; i < boundary.size(); ++i)
    d = std::min(d, segment_distance(x, boundary[i], boundary[(i + 1) % boundary.size()]));
  return contains(x) ? d : -d;
}

// ---- the envelope file ----
const EnvelopeThrow* EnvelopeFile::nearest(const Vec2& x) const {
  const EnvelopeThrow* best = nullptr;
  double d = 1e300;
  for (const auto& t : throws) {
    if (!t.landed) continue;
    const double e = std::hypot(t.landing[0] - x[0], t.landing[2] - x[1]);
    if (e < d) d = e, best = &t;
  }
  return best;
}

std::string to_json(const EnvelopeFile& e) {
  nlohmann::json j;
  j["format"] = "lancio throw envelope 1";
  j["plane_y"] = e.envelope.plane_y;
  j["boundary"] = nlohmann::json::array();
  for (const auto& p : e.envelope.boundary) j["boundary"].push_back(p);
  j["setup_palm"] = e.setup_palm;
  j["model_fingerprint"] = e.model_fingerprint;
  j["throws"] = nlohmann::json::array();
  for (const auto& t : e.throws)
    j["throws"].push_back({{"id", t.id},
                           {"primitive", nlohmann::json::parse(to_json(t.primitive))},
                           {"target", t.target},
                           {"landing", t.landed ? nlohmann::json(t.landing) : nlohmann::json(nullptr)}});
  return j.dump(2);
}

EnvelopeFile envelope_from_json(const std::string& text, const std::string& file) {
  EnvelopeFile e;
  try {
    const auto j = nlohmann::json::parse(text);
    if (j.value("format", std::string()) != "lancio throw envelope 1")
      throw std::invalid_argument(
          file + ": not a lancio throw envelope (its \"format\" is not \"lancio throw envelope 1\")");
    e.envelope.plane_y = j.at("plane_y").get<double>();
    for (const auto& p : j.at("boundary")) e.envelope.boundary.push_back(p.get<Vec2>());
    e.setup_palm = j.at("setup_palm").get<Vec3>();
    e.model_fingerprint = j.value("model_fingerprint", std::string());
    for (const auto& t : j.at("throws")) {
      EnvelopeThrow et;
      et.id = t.value("id", std::string());
      et.primitive = primitive_from_json(t.at("primitive").dump());
      et.target = t.at("target").get<Vec3>();
      if (!t.at("landing").is_null()) {
        et.landing = t.at("landing").get<Vec3>();
        et.landed = true;
      }
      e.throws.push_back(std::move(et));
    }
  } catch (const nlohmann::json::exception& ex) {
    throw std::invalid_argument(file + ": " + ex.what());
  }
  if (e.envelope.boundary.size() < 3) throw std::invalid_argument(file + ": boundary: fewer than 3 points");
  for (const auto& p : e.envelope.boundary)
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]))
      throw std::invalid_argument(file + ": boundary: not finite");
  return e;
}

EnvelopeFile read_envelope(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return envelope_from_json(ss.str(), path);
}

std::unique_ptr<plan::Plan> bare_plan(const Primitive& prim, const Vec3& palm, std::uint32_t dt_us) {
  auto p = std::make_unique<plan::Plan>();
  p->dt_us = dt_us;
  p->steps = static_cast<std::uint16_t>(prim.steps());
  p->modes.fill(plan::JointMode::velocity);
  const RowMatrix u = prim.commands();
  for (int k = 0; k < prim.steps(); ++k) {
    for (int j = 0; j < 7; ++j)
      p->commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = u(k, j);
    p->predicted_palm[static_cast<std::size_t>(k)] = palm;
  }
  p->target = palm;
  if (prim.hand_open_step >= 0) {
    const long lead_steps =
        std::lround(static_cast<double>(p->hand_open_lead_us) / static_cast<double>(dt_us));
    p->release_step =
        static_cast<std::int32_t>(std::min<long>(prim.hand_open_step + lead_steps, prim.steps() - 1));
  }
  return p;
}

}  // namespace lancio::throwing
