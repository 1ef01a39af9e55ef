// Per-tick compute time of lancio-rt: Controller::tick (drain 17 frames, supervise, mailbox poll, execute one
// plan step, one model step, transmit the velocity commands, record telemetry) on the fake robot's in-memory
// bus, with a 1000-step plan and its model: NARX hidden 20 / delays 2, NARX hidden 32 / delays 3 (the
// demo's), LSTM-41, or no model (the plan alone); the *_compensated rows also correct every step online (the
// model's Jacobian over [compensation] jacobian_steps = 10, the default: 8 x 10 more model steps, and the
// damped least squares).
//
// Each benchmark iteration is one plan-streaming tick, timed alone with clock_gettime(CLOCK_MONOTONIC)
// (UseManualTime: the fake boards' step, the telemetry pop and the plan restarts between ticks are not
// timed). BM_UploadTick times the tick that answers an upload instead (the controller ready, the staged slot
// filled and the upload posted between ticks, as the command server does). Google Benchmark reports the mean;
// the counters p50_us, p99_us, p999_us and max_us are percentiles of the same iterations (100 000 by
// default).
//
//   build/r5/tests/bench/rt_tick_bench --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <ctime>
#include <vector>

#include "rt_bench_rig.hpp"

namespace {

using namespace lancio;

std::int64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

double percentile_us(const std::vector<std::int64_t>& sorted, double q) {
  if (sorted.empty()) return 0;
  const auto i = static_cast<std::size_t>(q * static_cast<double>(sorted.size() - 1) + 0.5);
  return static_cast<double>(sorted[std::min(i, sorted.size() - 1)]) * 1e-3;
}

void BM_Tick(benchmark::State& state, bench::ModelChoice choice, bool compensate) {
  auto rig = std::make_unique<bench::TickRig>(choice, compensate);
  std::int64_t corrected = 0;
  std::vector<std::int64_t> samples;
  samples.reserve(static_cast<std::size_t>(state.max_iterations));
  for (auto _ : state) {
    rig->to_next_plan_step();
    const std::int64_t t0 = now_ns();
    rig->tick();
    const std::int64_t t1 = now_ns();
    state.SetIterationTime(static_cast<double>(t1 - t0) * 1e-9);
    samples.push_back(t1 - t0);
    if (rig->corrected()) ++corrected;
    rig->after_tick();
    if (rig->last_step() < 0) state.SkipWithError("the timed tick streamed no plan step");
  }
  if (compensate && corrected != state.iterations()) state.SkipWithError("a timed tick was not corrected");
  std::sort(samples.begin(), samples.end());
  state.counters["p50_us"] = percentile_us(samples, 0.50);
  state.counters["p99_us"] = percentile_us(samples, 0.99);
  state.counters["p999_us"] = percentile_us(samples, 0.999);
  state.counters["max_us"] = samples.empty() ? 0 : static_cast<double>(samples.back()) * 1e-3;
  state.counters["plans"] = rig->plans_started();
}

// The tick that takes an upload from the mailbox (the controller ready, no plan running): the staged slot is
// filled and the upload posted between ticks, as the command server does; the timed tick answers it.
void BM_UploadTick(benchmark::State& state, bench::ModelChoice choice) {
  auto rig = std::make_unique<bench::TickRig>(choice);
  std::vector<std::int64_t> samples;
  samples.reserve(static_cast<std::size_t>(state.max_iterations));
  for (auto _ : state) {
    rig->post_upload();
    const std::int64_t t0 = now_ns();
    rig->tick();
    const std::int64_t t1 = now_ns();
    state.SetIterationTime(static_cast<double>(t1 - t0) * 1e-9);
    samples.push_back(t1 - t0);
    rig->expect_upload_accepted();
    rig->after_tick();
  }
  std::sort(samples.begin(), samples.end());
  state.counters["p50_us"] = percentile_us(samples, 0.50);
  state.counters["p99_us"] = percentile_us(samples, 0.99);
  state.counters["p999_us"] = percentile_us(samples, 0.999);
  state.counters["max_us"] = samples.empty() ? 0 : static_cast<double>(samples.back()) * 1e-3;
}

BENCHMARK_CAPTURE(BM_Tick, narx_h20_d2, bench::ModelChoice::narx, false)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, narx_h32_d3, bench::ModelChoice::narx32, false)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, lstm_41, bench::ModelChoice::lstm, false)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, plan_only, bench::ModelChoice::none, false)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, narx_h20_d2_compensated, bench::ModelChoice::narx, true)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, narx_h32_d3_compensated, bench::ModelChoice::narx32, true)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Tick, lstm_41_compensated, bench::ModelChoice::lstm, true)
    ->UseManualTime()
    ->Iterations(100000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_UploadTick, narx_h32_d3, bench::ModelChoice::narx32)
    ->UseManualTime()
    ->Iterations(10000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_UploadTick, lstm_41, bench::ModelChoice::lstm)
    ->UseManualTime()
    ->Iterations(10000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_UploadTick, plan_only, bench::ModelChoice::none)
    ->UseManualTime()
    ->Iterations(10000)
    ->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
