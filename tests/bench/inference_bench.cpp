// Step time of the fixed-capacity inference kernels (inference.hpp) vs the plain dynamic-size Eigen reference
// (tests/common/inference_reference.hpp), closed loop, on random models and a cycling 200-step command
// sequence.
//   NARX hidden 20 / delays 2 (and the format maximum, hidden 64 / delays 8), LSTM hidden 41 and 128.
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "../common/inference_reference.hpp"
#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"

namespace {

using namespace lancio::model;

constexpr Palm kSetup = lancio::robot::kSetupPalm;
constexpr int kSequence = 200;

std::unique_ptr<Model> random_model(Kind kind, int hidden, int ny, int nu) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(hidden * 131 + ny * 7 + nu));
  auto m = std::make_unique<Model>();
  m->kind = kind;
  m->hidden = static_cast<std::uint16_t>(hidden);
  m->output_delays = static_cast<std::uint16_t>(ny);
  m->input_delays = static_cast<std::uint16_t>(nu);
  for (int j = 0; j < kInputs; ++j) m->input_norm.scale[j] = 20.0;
  m->output_norm.offset = kSetup;
  m->output_norm.scale = {0.05, 0.05, 0.05};
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  const double gain = 1.0 / std::sqrt(static_cast<double>(hidden));
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = gain * d(rng);
  return m;
}

std::vector<Command> commands() {
  std::vector<Command> u(kSequence);
  for (int k = 0; k < kSequence; ++k)
    for (int j = 0; j < kInputs; ++j) u[k][j] = 20.0 * std::sin(0.05 * k * (j + 1) + j);
  return u;
}

std::vector<Eigen::VectorXd> commands_dynamic() {
  std::vector<Eigen::VectorXd> out;
  for (const Command& c : commands()) out.push_back(Eigen::Map<const Eigen::Matrix<double, 7, 1>>(c.data()));
  return out;
}

void BM_NarxFixed(benchmark::State& state) {
  const int h = static_cast<int>(state.range(0)), d = static_cast<int>(state.range(1));
  const auto m = random_model(Kind::narx, h, d, d);
  const auto u = commands();
  NarxKernel<> k;
  if (!k.configure(*m).ok()) state.SkipWithError("configure");
  k.reset(kSetup, u[0]);
  int i = 0;
  for (auto _ : state) {
    Palm y = k.step(u[i]);
    benchmark::DoNotOptimize(y);
    if (++i == kSequence) i = 0, k.reset(kSetup, u[0]);
  }
}

void BM_NarxReference(benchmark::State& state) {
  const int h = static_cast<int>(state.range(0)), d = static_cast<int>(state.range(1));
  const auto m = random_model(Kind::narx, h, d, d);
  const auto u = commands_dynamic();
  reference::Narx r(*m);
  const Eigen::VectorXd y0 = Eigen::Map<const Eigen::Vector3d>(kSetup.data());
  r.reset(y0, u[0]);
  int i = 0;
  for (auto _ : state) {
    Eigen::VectorXd y = r.step(u[i]);
    benchmark::DoNotOptimize(y.data());
    if (++i == kSequence) i = 0, r.reset(y0, u[0]);
  }
}

void BM_LstmFixed(benchmark::State& state) {
  const int h = static_cast<int>(state.range(0));
  const auto m = random_model(Kind::lstm, h, 0, 0);
  const auto u = commands();
  LstmKernel<> k;
  if (!k.configure(*m).ok()) state.SkipWithError("configure");
  int i = 0;
  for (auto _ : state) {
    Palm y = k.step(u[i]);
    benchmark::DoNotOptimize(y);
    if (++i == kSequence) i = 0, k.reset();
  }
}

// The kernel with its capacity equal to the model (LstmKernel<41>), to show capacity does not cost time.
void BM_Lstm41ExactCapacity(benchmark::State& state) {
  const auto m = random_model(Kind::lstm, 41, 0, 0);
  const auto u = commands();
  LstmKernel<41> k;
  if (!k.configure(*m).ok()) state.SkipWithError("configure");
  int i = 0;
  for (auto _ : state) {
    Palm y = k.step(u[i]);
    benchmark::DoNotOptimize(y);
    if (++i == kSequence) i = 0, k.reset();
  }
}

void BM_LstmReference(benchmark::State& state) {
  const int h = static_cast<int>(state.range(0));
  const auto m = random_model(Kind::lstm, h, 0, 0);
  const auto u = commands_dynamic();
  reference::Lstm r(*m);
  int i = 0;
  for (auto _ : state) {
    Eigen::VectorXd y = r.step(u[i]);
    benchmark::DoNotOptimize(y.data());
    if (++i == kSequence) i = 0, r.reset();
  }
}

BENCHMARK(BM_NarxFixed)->Args({20, 2})->Args({64, 8});
BENCHMARK(BM_NarxReference)->Args({20, 2})->Args({64, 8});
BENCHMARK(BM_LstmFixed)->Arg(41)->Arg(128);
BENCHMARK(BM_Lstm41ExactCapacity);
BENCHMARK(BM_LstmReference)->Arg(41)->Arg(128);

}  // namespace

BENCHMARK_MAIN();
