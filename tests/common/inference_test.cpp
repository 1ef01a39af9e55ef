// Inference kernels: against a plain dynamic-size Eigen reference on random models and 200-step random input
// sequences, and proof that configure/reset/step never allocate (counting operator new and malloc hooks, plus
// Eigen's EIGEN_RUNTIME_NO_MALLOC with an eigen_assert that counts instead of depending on NDEBUG).
#include <atomic>
#include <cstdlib>
#include <new>

namespace lancio_test {
inline std::atomic<long> eigen_assert_failures{0};
inline std::atomic<long> news{0};
inline std::atomic<long> mallocs{0};
}  // namespace lancio_test

#ifndef EIGEN_RUNTIME_NO_MALLOC
#define EIGEN_RUNTIME_NO_MALLOC
#endif
// Eigen reports a heap allocation while malloc is disallowed through eigen_assert; count it (and any other
// Eigen assertion) whatever NDEBUG says.
#define eigen_assert(x) ((x) ? static_cast<void>(0) : static_cast<void>(++lancio_test::eigen_assert_failures))

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>

#include "inference_reference.hpp"
#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"
#include "linear_model.hpp"

// ---- Allocation hooks -------------------------------------------------------------------------------------
// operator new (all forms this binary uses) is replaced and counted; under glibc without a sanitizer, malloc
// and friends are interposed too (forwarding to glibc's __libc_* entry points), so C allocations count as
// well.
#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define LANCIO_TEST_SANITIZED 1
#endif
#endif
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__) && \
    !defined(LANCIO_TEST_SANITIZED)
#define LANCIO_TEST_MALLOC_HOOK 1
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t n) noexcept {
  ++lancio_test::mallocs;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t size) noexcept {
  ++lancio_test::mallocs;
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t n) noexcept {
  ++lancio_test::mallocs;
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t alignment, std::size_t n) noexcept {
  ++lancio_test::mallocs;
  return __libc_memalign(alignment, n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) noexcept {
  ++lancio_test::mallocs;
  void* p = __libc_memalign(alignment, n);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept {
  __libc_free(p);
}
}
#endif

void* operator new(std::size_t n) {
  ++lancio_test::news;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  return ::operator new(n);
}
void* operator new(std::size_t n, std::align_val_t a) {
  ++lancio_test::news;
  const auto al = static_cast<std::size_t>(a);
  if (void* p = std::aligned_alloc(al, (n + al - 1) / al * al)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n, std::align_val_t a) {
  return ::operator new(n, a);
}
// Out of line, so GCC does not pair the free() with the operator new it sees inlined
// (-Wmismatched-new-delete).
[[gnu::noinline]] static void release(void* p) noexcept {
  std::free(p);
}
void operator delete(void* p) noexcept {
  release(p);
}
void operator delete[](void* p) noexcept {
  release(p);
}
void operator delete(void* p, std::size_t) noexcept {
  release(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  release(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  release(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  release(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  release(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  release(p);
}

namespace lancio::model {
namespace {

struct Allocations {
  long news = 0, mallocs = 0, eigen = 0;
  long total() const { return news + mallocs + eigen; }
};

// Counts allocations between construction and stop(); Eigen heap allocation is forbidden meanwhile.
class AllocationWatch {
 public:
  AllocationWatch()
      : news_(lancio_test::news), mallocs_(lancio_test::mallocs), eigen_(lancio_test::eigen_assert_failures) {
    Eigen::internal::set_is_malloc_allowed(false);
  }
  Allocations stop() {
    Eigen::internal::set_is_malloc_allowed(true);
    return {lancio_test::news - news_, lancio_test::mallocs - mallocs_,
            lancio_test::eigen_assert_failures - eigen_};
  }

 private:
  long news_, mallocs_, eigen_;
};

constexpr Palm kSetup = robot::kSetupPalm;

void randomise_norm(Model& m, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> off(-2.0, 2.0), sc(5.0, 30.0), poff(-0.01, 0.01), psc(0.03, 0.1);
  for (int j = 0; j < kInputs; ++j) {
    m.input_norm.offset[j] = off(rng);
    m.input_norm.scale[j] = sc(rng);
  }
  for (int a = 0; a < kOutputs; ++a) {
    m.output_norm.offset[a] = kSetup[a] + poff(rng);
    m.output_norm.scale[a] = psc(rng);
  }
}

// Fills a block of weights (gain / sqrt(fan_in)) or biases.
void fill(Model& m, std::size_t at, std::size_t n, double scale, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> d(-scale, scale);
  for (std::size_t i = 0; i < n; ++i) m.weights[at + i] = d(rng);
}

std::unique_ptr<Model> random_narx(int hidden, int ny, int nu, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto m = std::make_unique<Model>();
  m->kind = Kind::narx;
  m->hidden = static_cast<std::uint16_t>(hidden);
  m->output_delays = static_cast<std::uint16_t>(ny);
  m->input_delays = static_cast<std::uint16_t>(nu);
  randomise_norm(*m, rng);
  const NarxLayout l = m->narx();
  fill(*m, l.w1, l.b1 - l.w1, 1.5 / std::sqrt(l.regressors), rng);
  fill(*m, l.b1, static_cast<std::size_t>(hidden), 0.2, rng);
  fill(*m, l.w2, l.b2 - l.w2, 1.0 / std::sqrt(hidden), rng);
  fill(*m, l.b2, 3, 0.2, rng);
  return m;
}

std::unique_ptr<Model> random_lstm(int hidden, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto m = std::make_unique<Model>();
  m->kind = Kind::lstm;
  m->hidden = static_cast<std::uint16_t>(hidden);
  randomise_norm(*m, rng);
  const LstmLayout l = m->lstm();
  fill(*m, 0, l.count, 1.0 / std::sqrt(hidden), rng);  // PyTorch's default init range
  return m;
}

// A random, smooth command sequence (deg/s) and a measured palm trajectory around the setup posture.
struct Sequence {
  std::vector<Command> u;
  std::vector<Palm> y;
};
Sequence random_sequence(int steps, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> freq(0.1, 2.0), phase(0.0, 6.28), amp(5.0, 40.0), noise(-1.0, 1.0);
  std::array<double, kInputs> f{}, p{}, a{};
  for (int j = 0; j < kInputs; ++j) f[j] = freq(rng), p[j] = phase(rng), a[j] = amp(rng);
  Sequence s;
  for (int k = 0; k < steps; ++k) {
    const double t = 0.01 * k;
    Command u;
    for (int j = 0; j < kInputs; ++j) u[j] = a[j] * std::sin(6.283 * f[j] * t + p[j]) + noise(rng);
    s.u.push_back(u);
    s.y.push_back({kSetup[0] + 0.05 * std::sin(t), kSetup[1] + 0.04 * std::cos(1.3 * t),
                   kSetup[2] + 0.03 * std::sin(0.7 * t)});
  }
  return s;
}

Eigen::VectorXd vec(const Palm& y) {
  return Eigen::Map<const Eigen::Vector3d>(y.data());
}
Eigen::VectorXd vec(const Command& u) {
  return Eigen::Map<const Eigen::Matrix<double, 7, 1>>(u.data());
}

// Relative error of a prediction, both in physical units and in normalised output units (the stricter one,
// since the palm's offset dominates its magnitude).
struct ErrorTracker {
  const Model& m;
  double physical = 0.0, normalised = 0.0;
  int nonfinite = 0;
  void add(const Palm& y, const Eigen::VectorXd& ref) {
    double dy = 0.0, ry = 0.0, dn = 0.0, rn = 0.0;
    for (int a = 0; a < kOutputs; ++a) {
      if (!std::isfinite(y[a])) ++nonfinite;
      dy = std::max(dy, std::fabs(y[a] - ref(a)));
      ry = std::max(ry, std::fabs(ref(a)));
      const double yn = (y[a] - m.output_norm.offset[a]) / m.output_norm.scale[a];
      const double refn = (ref(a) - m.output_norm.offset[a]) / m.output_norm.scale[a];
      dn = std::max(dn, std::fabs(yn - refn));
      rn = std::max(rn, std::fabs(refn));
    }
    physical = std::max(physical, dy / ry);
    normalised = std::max(normalised, dn / std::max(1.0, rn));
  }
};

constexpr double kTolerance = 1e-6;
constexpr int kSteps = 200;

enum class Mode { closed, open, mixed };

template <typename Kernel>
void compare_narx(const Model& m, Mode mode, std::uint64_t seed) {
  const Sequence s = random_sequence(kSteps, seed);
  Kernel kernel;
  ASSERT_TRUE(kernel.configure(m).ok());
  reference::Narx ref(m);
  const Command u0 = s.u[0];
  kernel.reset(kSetup, u0);
  ref.reset(vec(kSetup), vec(u0));
  ErrorTracker err{m};
  double spread = 0.0;  // how far the prediction moves: the test must not compare constants
  for (int k = 0; k < kSteps; ++k) {
    const bool measured = mode == Mode::open || (mode == Mode::mixed && k < kSteps / 2);
    const Palm y = measured ? kernel.step(s.u[k], s.y[k]) : kernel.step(s.u[k]);
    const Eigen::VectorXd r = measured ? ref.step(vec(s.u[k]), vec(s.y[k])) : ref.step(vec(s.u[k]));
    err.add(y, r);
    spread = std::max(spread, std::fabs(y[1] - kSetup[1]));
  }
  EXPECT_EQ(err.nonfinite, 0);
  EXPECT_LE(err.physical, kTolerance);
  EXPECT_LE(err.normalised, kTolerance);
  EXPECT_GT(spread, 1e-3);
  std::printf("  NARX h=%d ny=%d nu=%d mode=%d: max rel error %.2e (physical) %.2e (normalised)\n", m.hidden,
              m.output_delays, m.input_delays, static_cast<int>(mode), err.physical, err.normalised);
}

template <typename Kernel>
void compare_lstm(const Model& m, std::uint64_t seed) {
  const Sequence s = random_sequence(kSteps, seed);
  Kernel kernel;
  ASSERT_TRUE(kernel.configure(m).ok());
  reference::Lstm ref(m);
  ErrorTracker err{m};
  double spread = 0.0;
  for (int pass = 0; pass < 2; ++pass) {  // the second pass checks reset()
    kernel.reset();
    ref.reset();
    for (int k = 0; k < kSteps; ++k) {
      const Palm y = kernel.step(s.u[k]);
      err.add(y, ref.step(vec(s.u[k])));
      spread = std::max(spread, std::fabs(y[1] - m.output_norm.offset[1]));
    }
  }
  EXPECT_EQ(err.nonfinite, 0);
  EXPECT_LE(err.physical, kTolerance);
  EXPECT_LE(err.normalised, kTolerance);
  EXPECT_GT(spread, 1e-3);
  std::printf("  LSTM h=%d: max rel error %.2e (physical) %.2e (normalised)\n", m.hidden, err.physical,
              err.normalised);
}

struct NarxCase {
  int hidden, ny, nu;
};
const NarxCase kNarxCases[] = {{1, 1, 1}, {20, 2, 2}, {10, 3, 5}, {7, 1, 8}, {33, 8, 1}, {64, 8, 8}};

TEST(NarxKernel, MatchesTheReferenceClosedLoop) {
  std::uint64_t seed = 1;
  for (const auto& c : kNarxCases) {
    const auto m = random_narx(c.hidden, c.ny, c.nu, seed++);
    compare_narx<NarxKernel<>>(*m, Mode::closed, seed++);
  }
}

TEST(NarxKernel, MatchesTheReferenceOpenLoopAndMixed) {
  std::uint64_t seed = 100;
  for (const auto& c : kNarxCases) {
    const auto m = random_narx(c.hidden, c.ny, c.nu, seed++);
    compare_narx<NarxKernel<>>(*m, Mode::open, seed++);
    compare_narx<NarxKernel<>>(*m, Mode::mixed, seed++);
  }
}

TEST(NarxKernel, AnExactCapacityKernelMatchesToo) {
  const auto m = random_narx(20, 2, 2, 7);
  compare_narx<NarxKernel<20, 2, 2>>(*m, Mode::closed, 8);
  NarxKernel<20, 2, 2> small;
  ModelError why;
  EXPECT_EQ(small.configure(*random_narx(21, 2, 2, 9), &why).error(), Errc::out_of_range);
  EXPECT_EQ(why.field, "hidden");
  EXPECT_EQ(small.configure(*random_narx(20, 3, 2, 9), &why).error(), Errc::out_of_range);
  EXPECT_EQ(why.field, "output_delays");
  EXPECT_EQ(small.configure(*random_narx(20, 2, 3, 9), &why).error(), Errc::out_of_range);
  EXPECT_EQ(why.field, "input_delays");
  EXPECT_FALSE(small.configured());
}

TEST(LstmKernel, MatchesTheReference) {
  compare_lstm<LstmKernel<>>(*random_lstm(41, 11), 12);
  compare_lstm<LstmKernel<>>(*random_lstm(128, 13), 14);
  compare_lstm<LstmKernel<41>>(*random_lstm(41, 15), 16);
  compare_lstm<LstmKernel<>>(*random_lstm(1, 17), 18);
}

TEST(Kernels, WorkInPhysicalUnits) {
  // Zero weights except the output bias: the prediction is offset + scale * b2 whatever the input.
  auto m = random_narx(4, 2, 2, 21);
  const NarxLayout l = m->narx();
  std::fill(m->weights.begin(), m->weights.begin() + static_cast<std::ptrdiff_t>(l.count), 0.0);
  m->weights[l.b2 + 0] = 1.0, m->weights[l.b2 + 1] = -2.0, m->weights[l.b2 + 2] = 0.5;
  NarxKernel<> k;
  ASSERT_TRUE(k.configure(*m).ok());
  k.reset(kSetup, {});
  const Palm y = k.step({10, 20, 30, 40, 50, 60, 70});
  for (int a = 0; a < 3; ++a)
    EXPECT_DOUBLE_EQ(y[a], m->output_norm.offset[a] + m->output_norm.scale[a] * m->weights[l.b2 + a]);

  // One hidden unit reading u(t)[2] only, with W2 = identity-like: checks the input normalisation.
  auto n = random_narx(1, 1, 1, 22);
  std::fill(n->weights.begin(), n->weights.begin() + static_cast<std::ptrdiff_t>(n->narx().count), 0.0);
  n->weights[3 + 2] = 1.0;             // W1(0, 3 + 2): u(t) joint 2
  n->weights[n->narx().w2 + 0] = 1.0;  // W2(0, 0)
  ASSERT_TRUE(k.configure(*n).ok());
  k.reset(kSetup, {});
  Command u{};
  u[2] = 25.0;
  const double expected = std::tanh((25.0 - n->input_norm.offset[2]) / n->input_norm.scale[2]);
  EXPECT_DOUBLE_EQ(k.step(u)[0], n->output_norm.offset[0] + n->output_norm.scale[0] * expected);
}

TEST(Kernels, RefuseTheWrongKindAnInvalidModelAndPredictNaNUnconfigured) {
  NarxKernel<> narx;
  LstmKernel<> lstm;
  EXPECT_TRUE(std::isnan(narx.step(Command{})[0]));
  EXPECT_TRUE(std::isnan(lstm.step(Command{})[1]));
  ModelError why;
  EXPECT_EQ(narx.configure(*random_lstm(8, 1), &why).error(), Errc::invalid_argument);
  EXPECT_EQ(why.field, "kind");
  EXPECT_EQ(lstm.configure(*random_narx(8, 1, 1, 1), &why).error(), Errc::invalid_argument);
  EXPECT_EQ(why.field, "kind");
  auto bad = random_lstm(8, 2);
  bad->weights[5] = std::nan("");
  EXPECT_EQ(lstm.configure(*bad, &why).error(), Errc::invalid_argument);
  EXPECT_EQ(why.field, "weights");
  EXPECT_EQ(why.index, 5);
  EXPECT_EQ(LstmKernel<41>().configure(*random_lstm(42, 3), &why).error(), Errc::out_of_range);
  EXPECT_FALSE(narx.configured());
  EXPECT_FALSE(lstm.configured());
}

TEST(Predictor, RunsEitherKindBitForBitLikeItsKernel) {
  const Sequence s = random_sequence(50, 31);
  const auto n = random_narx(20, 2, 2, 32);
  const auto l = random_lstm(41, 33);
  Predictor p;
  NarxKernel<> nk;
  LstmKernel<> lk;
  ASSERT_TRUE(p.configure(*n).ok());
  ASSERT_TRUE(nk.configure(*n).ok());
  EXPECT_EQ(p.kind(), Kind::narx);
  p.reset(kSetup, s.u[0]);
  nk.reset(kSetup, s.u[0]);
  for (int k = 0; k < 50; ++k)
    EXPECT_EQ(k % 2 ? p.step(s.u[k]) : p.step(s.u[k], s.y[k]),
              k % 2 ? nk.step(s.u[k]) : nk.step(s.u[k], s.y[k]));
  ASSERT_TRUE(p.configure(*l).ok());
  ASSERT_TRUE(lk.configure(*l).ok());
  EXPECT_EQ(p.kind(), Kind::lstm);
  p.reset(kSetup, s.u[0]);
  for (int k = 0; k < 50; ++k) EXPECT_EQ(p.step(s.u[k], s.y[k]), lk.step(s.u[k]));
  auto bad = random_narx(20, 2, 2, 34);
  bad->weights[0] = std::nan("");
  EXPECT_FALSE(p.configure(*bad).ok());  // a refused model leaves the predictor as it was
  EXPECT_EQ(p.kind(), Kind::lstm);
  EXPECT_TRUE(std::isfinite(p.step(s.u[0])[0]));
}

// ---- the input Jacobian (online error compensation)
// -----------------------------------------------------------

TEST(Jacobian, OfALinearArmModelIsItsMatrix) {
  Model m;
  const auto a = test::arm_palm_per_deg();
  test::make_linear_model(m, a);
  Predictor p;
  ASSERT_TRUE(p.configure(m).ok());
  p.reset(kSetup, Command{});
  const Sequence s = random_sequence(30, 51);
  for (int k = 0; k < 20; ++k) (void)p.step(s.u[k]);  // anywhere along a plan: the arm is linear
  std::array<bool, kInputs> all;
  all.fill(true);
  PalmJacobian j;
  ASSERT_TRUE(p.jacobian(std::span<const Command>(s.u.data() + 20, 10), all, 1.0, 0.01, j));
  for (int r = 0; r < 3; ++r)
    // Linear to 2e-4: the model's tanh of the command integral over 1000 deg, a few degrees along this
    // sequence.
    for (int c = 0; c < kInputs; ++c)
      EXPECT_NEAR(j[r][c], a[r][c], 2e-4 * std::fabs(a[r][c]) + 1e-9) << r << "," << c;
}

// One step of a NARX (no command integral): d y(t+1) / d u(t) = W2 diag(1 - h^2) W1[:, u(t)], in physical
// units.
TEST(Jacobian, OneStepOfANarxIsItsAnalyticDerivative) {
  const auto m = random_narx(20, 2, 2, 52);
  Predictor p;
  ASSERT_TRUE(p.configure(*m).ok());
  const Sequence s = random_sequence(12, 53);
  p.reset(kSetup, s.u[0]);
  for (int k = 0; k < 10; ++k) (void)p.step(s.u[k], s.y[k]);
  // The regressor the next (closed-loop) step sees, newest first: y(t) (the last prediction), y(t-1) (the
  // last measurement), u(t) (the probed command), u(t-1).
  NarxKernel<> probe;
  ASSERT_TRUE(probe.configure(*m).ok());
  probe.reset(kSetup, s.u[0]);
  Palm y_now{};
  for (int k = 0; k < 10; ++k) y_now = probe.step(s.u[k], s.y[k]);
  const Command& u_next = s.u[10];
  Eigen::VectorXd r(m->narx().regressors);
  int i = 0;
  const Palm* outputs[] = {&y_now, &s.y[9]};
  for (const Palm* y : outputs)
    for (int a = 0; a < 3; ++a) r[i++] = ((*y)[a] - m->output_norm.offset[a]) / m->output_norm.scale[a];
  const Command* inputs[] = {&u_next, &s.u[9]};
  for (const Command* u : inputs)
    for (int j = 0; j < kInputs; ++j) r[i++] = ((*u)[j] - m->input_norm.offset[j]) / m->input_norm.scale[j];
  const NarxWeights w = narx_weights(static_cast<const Model&>(*m));
  const Eigen::VectorXd h = (w.w1 * r + w.b1).array().tanh().matrix();
  const Eigen::MatrixXd dy_dun =
      w.w2 * (1.0 - h.array().square()).matrix().asDiagonal() * w.w1.middleCols(6, kInputs);
  std::array<bool, kInputs> all;
  all.fill(true);
  PalmJacobian j;
  const double dt = 0.01, delta = 1e-4;
  ASSERT_TRUE(p.jacobian(std::span<const Command>(&u_next, 1), all, delta, dt, j));
  for (int a = 0; a < 3; ++a)
    for (int c = 0; c < kInputs; ++c) {
      const double analytic = dy_dun(a, c) * m->output_norm.scale[a] / m->input_norm.scale[c] / dt;
      EXPECT_NEAR(j[a][c], analytic, 1e-3 * std::fabs(analytic) + 1e-9) << a << "," << c;
    }
}

TEST(Jacobian, LeavesThePredictorsStateAndSkipsUnprobedJoints) {
  for (const auto& m : {random_narx(20, 2, 2, 54), random_lstm(41, 55)}) {
    Predictor p, twin;
    ASSERT_TRUE(p.configure(*m).ok());
    ASSERT_TRUE(twin.configure(*m).ok());
    const Sequence s = random_sequence(40, 56);
    p.reset(kSetup, s.u[0]);
    twin.reset(kSetup, s.u[0]);
    for (int k = 0; k < 20; ++k) EXPECT_EQ(p.step(s.u[k]), twin.step(s.u[k]));
    std::array<bool, kInputs> probe{};
    probe[1] = probe[3] = true;
    PalmJacobian j;
    ASSERT_TRUE(p.jacobian(std::span<const Command>(s.u.data() + 20, 10), probe, 1.0, 0.01, j));
    double probed = 0;
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < kInputs; ++c) {
        if (c == 1 || c == 3)
          probed += std::fabs(j[a][c]);
        else
          EXPECT_EQ(j[a][c], 0.0);
      }
    EXPECT_GT(probed, 0.0);
    for (int k = 20; k < 40; ++k) EXPECT_EQ(p.step(s.u[k]), twin.step(s.u[k]));  // bit for bit: untouched
  }
}

TEST(Jacobian, RefusesWhatItCannotCompute) {
  Predictor p;
  std::array<bool, kInputs> all;
  all.fill(true);
  const Command u{};
  PalmJacobian j;
  j[0][0] = 5;
  EXPECT_FALSE(p.jacobian(std::span<const Command>(&u, 1), all, 1.0, 0.01, j));  // no model bound
  EXPECT_EQ(j[0][0], 0.0);
  const auto m = random_narx(20, 2, 2, 57);
  ASSERT_TRUE(p.configure(*m).ok());
  p.reset(kSetup, u);
  EXPECT_FALSE(p.jacobian(std::span<const Command>(), all, 1.0, 0.01, j));
  EXPECT_FALSE(p.jacobian(std::span<const Command>(&u, 1), all, 0.0, 0.01, j));
  EXPECT_FALSE(p.jacobian(std::span<const Command>(&u, 1), all, 1.0, 0.0, j));
  EXPECT_TRUE(p.jacobian(std::span<const Command>(&u, 1), all, 1.0, 0.01, j));
}

TEST(Allocations, TheHooksSeeAllocations) {
  // Positive controls: each detector notices an allocation in the window.
  {
    AllocationWatch w;
    Eigen::VectorXd v(16);  // Eigen heap allocation while forbidden
    v.setOnes();
    const Allocations a = w.stop();
    EXPECT_GE(a.eigen, 1);
#ifdef LANCIO_TEST_MALLOC_HOOK
    EXPECT_GE(a.mallocs, 1);
#endif
    EXPECT_EQ(v.sum(), 16.0);
  }
  {
    AllocationWatch w;
    int* volatile p = new int(3);
    delete p;
    EXPECT_GE(w.stop().news, 1);
  }
}

TEST(Allocations, ConfigureResetStepAndJacobianNeverAllocate) {
  const Sequence s = random_sequence(kSteps, 41);
  const auto narx = random_narx(64, 8, 8, 42);
  const auto small = random_narx(20, 2, 2, 43);
  const auto lstm = random_lstm(128, 44);
  const auto lstm41 = random_lstm(41, 45);
  NarxKernel<> nk;
  NarxKernel<20, 2, 2> nk_small;
  LstmKernel<> lk;
  LstmKernel<41> lk41;
  Predictor p;
  double sink = 0.0;
  AllocationWatch w;
  const bool configured = nk.configure(*narx).ok() && nk_small.configure(*small).ok() &&
                          lk.configure(*lstm).ok() && lk41.configure(*lstm41).ok() && p.configure(*lstm).ok();
  nk.reset(kSetup, s.u[0]);
  nk_small.reset(kSetup, s.u[0]);
  lk.reset();
  lk41.reset();
  p.reset(kSetup, s.u[0]);
  for (int k = 0; k < kSteps; ++k) {
    sink += nk.step(s.u[k])[0] + nk.step(s.u[k], s.y[k])[1] + nk_small.step(s.u[k])[2];
    sink += lk.step(s.u[k])[0] + lk41.step(s.u[k])[1] + p.step(s.u[k], s.y[k])[2];
  }
  std::array<bool, kInputs> all;
  all.fill(true);
  PalmJacobian j;
  bool jacobians = p.jacobian(std::span<const Command>(s.u.data(), 50), all, 1.0, 0.01, j);  // LSTM-128
  sink += j[1][2];
  const bool reconfigured = p.configure(*narx).ok();
  p.reset(kSetup, s.u[0]);
  for (int k = 0; k < kSteps; ++k) sink += p.step(s.u[k])[0];
  jacobians =
      jacobians && p.jacobian(std::span<const Command>(s.u.data(), 50), all, 1.0, 0.01, j);  // NARX max
  sink += j[2][6];
  const Allocations a = w.stop();
  EXPECT_TRUE(configured && reconfigured);
  EXPECT_TRUE(jacobians);
  EXPECT_TRUE(std::isfinite(sink));
  EXPECT_EQ(a.news, 0);
  EXPECT_EQ(a.mallocs, 0);
  EXPECT_EQ(a.eigen, 0);
#ifndef LANCIO_TEST_MALLOC_HOOK
  std::printf("  (malloc hook off in this build: operator new and EIGEN_RUNTIME_NO_MALLOC only)\n");
#endif
}

}  // namespace
}  // namespace lancio::model
