// SocketCanBus speed on a vcan interface ($LANCIO_CAN, default vcan0). Run it through hil/with-vcan:
//   hil/with-vcan build/h1/tests/socketcan/socketcan_bench
// BM_Throughput/N: one socket sends N frames in one send(), another receives them all (frames/s = items/s).
// BM_RoundTrip{Thread,Process}: request frame -> responder (another thread / another process) -> response
// frame, measured at the requester (one iteration = one round trip).
#include <benchmark/benchmark.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "lancio/socketcan/socketcan_bus.hpp"

namespace {

using lancio::can::Frame;
using lancio::socketcan::Filter;
using lancio::socketcan::Options;
using lancio::socketcan::SocketCanBus;

constexpr std::uint32_t kRequest = 0x601;
constexpr std::uint32_t kResponse = 0x6F2;
constexpr std::uint32_t kStop = 0x6FF;

std::string can_name() {
  const char* n = std::getenv("LANCIO_CAN");
  return n != nullptr && *n != '\0' ? n : "vcan0";
}

std::unique_ptr<SocketCanBus> open_bus(std::span<const Filter> filters = {}) {
  Options o;
  o.filters = filters;
  o.error_frames = false;
  auto r = SocketCanBus::open(can_name(), o);
  if (!r) {
    std::fprintf(stderr, "socketcan_bench: %s (run through hil/with-vcan)\n",
                 SocketCanBus::last_open_error().data());
    std::exit(2);
  }
  return std::move(r.value());
}

void BM_Throughput(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const std::array<Filter, 1> only{Filter{0x100, 0x700}};
  auto tx = open_bus();
  auto rx = open_bus(only);
  std::array<Frame, lancio::socketcan::kMaxBatch> out{};
  std::array<Frame, lancio::socketcan::kMaxBatch> in{};
  std::array<lancio::can::RxMeta, lancio::socketcan::kMaxBatch> meta{};
  for (std::size_t i = 0; i < n; ++i)
    out[i] = Frame{static_cast<std::uint32_t>(0x100 + i % 256), 8, {1, 2, 3, 4, 5, 6, 7, 8}};
  for (auto _ : state) {
    auto s = tx->send(std::span(out).first(n));
    if (!s || s.value() != n) {
      state.SkipWithError("send failed or short");
      break;
    }
    std::size_t got = 0;
    while (got < n) {
      auto r = rx->receive(std::span(in).subspan(got, n - got), std::span(meta).subspan(got, n - got));
      if (!r) {
        state.SkipWithError("receive failed");
        return;
      }
      got += r.value();
      if (got < n) (void)rx->wait_readable(100'000'000);
    }
    benchmark::DoNotOptimize(in);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * static_cast<std::int64_t>(n));
}
BENCHMARK(BM_Throughput)->Arg(1)->Arg(8)->Arg(64)->UseRealTime();

// Answers every request with a response until a stop frame arrives.
void respond(SocketCanBus& bus) {
  std::array<Frame, 16> in{};
  for (;;) {
    auto w = bus.wait_readable(-1);
    if (!w) return;
    auto r = bus.receive(in, {});
    if (!r) return;
    for (std::size_t i = 0; i < r.value(); ++i) {
      if (in[i].id == kStop) return;
      Frame reply = in[i];
      reply.id = kResponse;
      (void)bus.send(std::span(&reply, 1));
    }
  }
}

void round_trips(benchmark::State& state, SocketCanBus& requester) {
  Frame req{kRequest, 8, {}};
  std::array<Frame, 4> in{};
  std::uint32_t seq = 0;
  for (auto _ : state) {
    ++seq;
    std::memcpy(req.data.data(), &seq, sizeof seq);
    if (!requester.send(std::span(&req, 1))) {
      state.SkipWithError("send failed");
      break;
    }
    bool answered = false;
    while (!answered) {
      auto w = requester.wait_readable(1'000'000'000);
      if (!w || !w.value()) {
        state.SkipWithError("no response within 1 s");
        return;
      }
      auto r = requester.receive(in, {});
      if (!r) {
        state.SkipWithError("receive failed");
        return;
      }
      for (std::size_t i = 0; i < r.value(); ++i) {
        std::uint32_t got = 0;
        std::memcpy(&got, in[i].data.data(), sizeof got);
        answered = answered || got == seq;
      }
    }
  }
}

const std::array<Filter, 2> kResponderFilters{Filter{kRequest, 0x7FF}, Filter{kStop, 0x7FF}};
const std::array<Filter, 1> kRequesterFilters{Filter{kResponse, 0x7FF}};

void BM_RoundTripThread(benchmark::State& state) {
  auto responder = open_bus(kResponderFilters);
  auto requester = open_bus(kRequesterFilters);
  std::thread t([&] { respond(*responder); });
  round_trips(state, *requester);
  const Frame stop{kStop, 0, {}};
  (void)requester->send(std::span(&stop, 1));
  t.join();
}
BENCHMARK(BM_RoundTripThread)->UseRealTime();

void BM_RoundTripProcess(benchmark::State& state) {
  int ready[2];
  if (::pipe(ready) != 0) {
    state.SkipWithError("pipe failed");
    return;
  }
  const pid_t child = ::fork();
  if (child == 0) {
    ::close(ready[0]);
    auto responder = open_bus(kResponderFilters);
    char c = 'r';
    (void)!::write(ready[1], &c, 1);
    respond(*responder);
    ::_exit(0);
  }
  ::close(ready[1]);
  char c = 0;
  (void)!::read(ready[0], &c, 1);
  ::close(ready[0]);
  auto requester = open_bus(kRequesterFilters);
  round_trips(state, *requester);
  const Frame stop{kStop, 0, {}};
  (void)requester->send(std::span(&stop, 1));
  int status = 0;
  ::waitpid(child, &status, 0);
}
BENCHMARK(BM_RoundTripProcess)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
