#pragma once
// Helpers for the command server tests: plans, key files, a raw client that speaks common/command.hpp (so
// tests can also send broken messages), and a fake loop that serves the Mailbox the way lancio-rt's loop
// does.
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <arpa/inet.h>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "lancio/common/command.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/rt/auth.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/telemetry.hpp"

// Tests of keys, signing and TCP need the HMAC (libsodium); a build without it (the aarch64 cross build)
// refuses them at start, which other tests check, so these are skipped there rather than failed.
#define LANCIO_REQUIRE_HMAC()                                                                 \
  do {                                                                                        \
    if (!::lancio::rt::auth::available()) GTEST_SKIP() << "built without libsodium: no HMAC"; \
  } while (0)

namespace lancio::test {

inline plan::PlanLimits test_limits() {
  plan::PlanLimits l;
  l.max_velocity_deg_s.fill(50.0);
  l.max_torque_nm.fill(4.0);
  return l;
}

inline std::unique_ptr<plan::Plan> sample_plan(int steps = 50, double command = 10.0) {
  auto p = std::make_unique<plan::Plan>();
  p->steps = static_cast<std::uint16_t>(steps);
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j) p->commands[k][j] = command * ((j % 2) ? 1 : -1);
    p->predicted_palm[k] = {0.1141, 0.5582 + 0.0005 * k, 0.2639};
  }
  p->target = {0.2, 0.6, 0.3};
  return p;
}

inline std::vector<std::uint8_t> bytes_of(const plan::Plan& p) {
  std::vector<std::uint8_t> b(plan::serialized_size(p));
  plan::serialize(p, b);
  return b;
}

inline std::unique_ptr<model::Model> sample_model() {
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::narx;
  m->hidden = 4;
  m->output_delays = 1;
  m->input_delays = 1;
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = 0.01 * static_cast<double>(i % 7);
  return m;
}

inline std::vector<std::uint8_t> bytes_of(const model::Model& m) {
  std::vector<std::uint8_t> b(model::serialized_size(m));
  model::serialize(m, b);
  return b;
}

// A temporary directory removed at the end of the test.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    char tmpl[] = "/tmp/lancio-test-XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

inline std::string write_file(const std::string& path, std::span<const std::uint8_t> bytes,
                              mode_t mode = 0600) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, mode);
  if (fd >= 0) {
    [[maybe_unused]] const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    ::fchmod(fd, mode);
    ::close(fd);
  }
  return path;
}

inline command::Key test_key() {
  command::Key k{};
  for (std::size_t i = 0; i < k.size(); ++i) k[i] = static_cast<std::uint8_t>(i * 7 + 1);
  return k;
}

// A received message, decoded.
struct Received {
  command::Header header;
  std::vector<std::uint8_t> bytes;
  bool tag_ok = false;
  command::ResultView result;  // when header.type == result (reason points into bytes)
  command::StatusInfo status;  // when status_report
  command::TelemetrySample telemetry;
};

// A blocking client over a UNIX or TCP socket, speaking the raw message format.
class RawClient {
 public:
  static RawClient unix_socket(const std::string& path) {
    RawClient c;
    c.fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
    if (::connect(c.fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      ::close(c.fd_);
      c.fd_ = -1;
    }
    return c;
  }
  static RawClient tcp(std::uint16_t port) {
    RawClient c;
    c.fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(c.fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      ::close(c.fd_);
      c.fd_ = -1;
    }
    return c;
  }
  RawClient() = default;
  RawClient(RawClient&& o) noexcept : fd_(o.fd_), key_(o.key_) { o.fd_ = -1; }
  RawClient& operator=(RawClient&& o) noexcept {
    std::swap(fd_, o.fd_);
    key_ = o.key_;
    return *this;
  }
  ~RawClient() {
    if (fd_ >= 0) ::close(fd_);
  }
  bool connected() const { return fd_ >= 0; }
  void set_key(const command::Key& key) { key_ = key; }

  // Builds a message (signed if a key is set, unless sign == false).
  std::vector<std::uint8_t> build(command::Type type, std::uint64_t seq,
                                  std::span<const std::uint8_t> payload,
                                  std::optional<bool> sign = std::nullopt) const {
    command::Header h;
    h.type = type;
    h.sequence = seq;
    h.payload_length = static_cast<std::uint32_t>(payload.size());
    const bool s = sign.value_or(key_.has_value());
    h.flags = s ? command::kFlagSigned : 0;
    std::vector<std::uint8_t> out(command::message_size(h));
    command::write_message(h, payload, out);
    if (s && key_) rt::auth::sign(*key_, command::signing_input(out), command::tag_of(out));
    return out;
  }
  bool send_raw(std::span<const std::uint8_t> bytes) {
    std::size_t off = 0;
    while (off < bytes.size()) {
      const ssize_t w = ::send(fd_, bytes.data() + off, bytes.size() - off, MSG_NOSIGNAL);
      if (w <= 0) return false;
      off += static_cast<std::size_t>(w);
    }
    return true;
  }
  bool send(command::Type type, std::uint64_t seq, std::span<const std::uint8_t> payload = {}) {
    return send_raw(build(type, seq, payload));
  }

  // Reads one whole message (waits up to timeout). nullopt on timeout / close / a bad message.
  std::optional<Received> receive(std::chrono::milliseconds timeout = std::chrono::milliseconds(3000)) {
    std::vector<std::uint8_t> buf(command::kHeaderBytes);
    if (!read_exact(buf.data(), buf.size(), timeout)) return std::nullopt;
    command::Header h;
    command::CommandError e;
    if (!command::parse_header(buf, h, e)) return std::nullopt;
    buf.resize(command::message_size(h));
    if (!read_exact(buf.data() + command::kHeaderBytes, buf.size() - command::kHeaderBytes, timeout))
      return std::nullopt;
    Received r;
    r.header = h;
    r.bytes = std::move(buf);
    command::MessageView m;
    if (!command::parse_message(r.bytes, m, e)) return std::nullopt;
    if (h.is_signed() && key_) r.tag_ok = rt::auth::verify(*key_, m.signing_input, m.tag);
    if (h.type == command::Type::result) command::parse_result(m.payload, r.result, e);
    if (h.type == command::Type::status_report) command::parse_status(m.payload, r.status, e);
    if (h.type == command::Type::telemetry) command::parse_telemetry(m.payload, r.telemetry, e);
    return r;
  }
  // Sends a request and reads its result and the status report that follows.
  struct Answer {
    bool ok = false;  // both messages arrived
    command::ResultCode code = command::ResultCode::malformed;
    std::string reason;
    command::StatusInfo status;
    std::uint64_t result_sequence = 0;
    bool signed_and_valid = false;
  };
  Answer request(command::Type type, std::uint64_t seq, std::span<const std::uint8_t> payload = {}) {
    Answer a;
    if (!send(type, seq, payload)) return a;
    return read_answer();
  }
  Answer read_answer() {
    Answer a;
    auto res = receive();
    while (res && res->header.type == command::Type::telemetry) res = receive();
    if (!res || res->header.type != command::Type::result) return a;
    a.code = res->result.code;
    a.reason = std::string(res->result.reason);
    a.result_sequence = res->header.sequence;
    a.signed_and_valid = res->header.is_signed() && res->tag_ok;
    auto st = receive();
    if (!st || st->header.type != command::Type::status_report) return a;
    a.status = st->status;
    a.ok = true;
    return a;
  }
  // true if the server closed the connection (within the timeout).
  bool closed_by_peer(std::chrono::milliseconds timeout = std::chrono::milliseconds(3000)) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return false;
    std::uint8_t b[4096];
    for (;;) {
      const ssize_t n = ::recv(fd_, b, sizeof b, MSG_DONTWAIT);
      if (n == 0) return true;
      if (n < 0) {
        if (errno == EAGAIN) {
          if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return false;
          continue;
        }
        return true;
      }
    }
  }

 private:
  bool read_exact(std::uint8_t* p, std::size_t n, std::chrono::milliseconds timeout) {
    std::size_t off = 0;
    while (off < n) {
      pollfd pfd{fd_, POLLIN, 0};
      if (::poll(&pfd, 1, static_cast<int>(timeout.count())) <= 0) return false;
      const ssize_t r = ::recv(fd_, p + off, n - off, 0);
      if (r <= 0) return false;
      off += static_cast<std::size_t>(r);
    }
    return true;
  }
  int fd_ = -1;
  std::optional<command::Key> key_;
};

inline std::vector<std::uint8_t> upload_payload(std::span<const std::uint8_t> plan_bytes,
                                                command::ModelSource source = command::ModelSource::none,
                                                std::span<const std::uint8_t> model_bytes = {},
                                                std::uint64_t reference = 0) {
  command::UploadView u;
  u.plan = plan_bytes;
  u.model_source = source;
  u.model = model_bytes;
  u.model_reference = reference;
  std::vector<std::uint8_t> out(command::upload_size(plan_bytes.size(), source, model_bytes.size()));
  command::write_upload(u, out);
  return out;
}

// The loop's side of the mailbox, as lancio-rt's Controller does it (without the bus): accepts uploads unless
// a fault is latched, start needs a plan, reset clears the fault.
class FakeLoop {
 public:
  FakeLoop(rt::Mailbox& mailbox, rt::PlanStore& store,
           std::function<void(const rt::TelemetryRecord&)> tick_hook = {}, int ticks_per_run = 0)
      : run_ticks(ticks_per_run), on_tick(std::move(tick_hook)), mailbox_(mailbox), store_(store) {
    thread_ = std::thread([this] { run(); });
  }
  ~FakeLoop() { stop(); }
  void stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
  }
  void latch_fault() { fault_.store(true); }
  std::atomic<int> handled{0};
  std::atomic<int> aborts{0};               // taken from the abort path
  std::atomic<bool> answer_requests{true};  // false: requests stay in the mailbox (a loop busy with one)
  // A started plan runs this many ticks (0: it ends at once); each tick calls on_tick.
  std::atomic<int> run_ticks{0};
  const std::function<void(const rt::TelemetryRecord&)> on_tick;

 private:
  void run() {
    while (!stop_.load()) {
      ++tick_;
      if (remaining_ > 0 && --remaining_ == 0) state_ = rt::State::holding;
      if (on_tick) {
        rt::TelemetryRecord rec;
        rec.tick = tick_;
        rec.state = static_cast<std::uint8_t>(state_);
        rec.plan_step = remaining_ > 0 && store_.has_active() ? store_.active().plan.steps - remaining_ : -1;
        rec.measured_palm = palm();
        rec.flags = rt::telemetry_flags::palm_valid;
        on_tick(rec);
      }
      rt::Request r;
      if (answer_requests.load() && mailbox_.poll(r)) {
        rt::Response resp;
        resp.id = r.id;
        resp.accepted = true;
        switch (r.type) {
          case rt::RequestType::upload:
            if (fault_.load()) {
              store_.reject_staged();
              resp.accepted = false;
              rt::copy_text(resp.reason, "fault latched: reset first");
            } else {
              store_.accept_staged();
              if (state_ != rt::State::running) state_ = rt::State::ready;
            }
            break;
          case rt::RequestType::start:
            if (fault_.load() || !store_.has_active()) {
              resp.accepted = false;
              rt::copy_text(resp.reason, fault_.load() ? "fault latched: reset first" : "no plan loaded");
            } else if (run_ticks.load() > 0) {
              state_ = rt::State::running;
              remaining_ = run_ticks.load();
            } else {
              state_ = rt::State::holding;  // a plan that ends at once
            }
            break;
          case rt::RequestType::abort:  // the server sends aborts by the abort path; kept for completeness
            state_ = rt::State::holding;
            remaining_ = 0;
            break;
          case rt::RequestType::reset:
            fault_.store(false);
            state_ = rt::State::ready;
            break;
          case rt::RequestType::status:
            break;
        }
        fill(resp.status);
        mailbox_.respond(resp);
        handled.fetch_add(1);
      }
      // The abort path, as the controller: after the request, every tick.
      if (mailbox_.poll_abort()) {
        if (state_ == rt::State::running) state_ = rt::State::holding;
        remaining_ = 0;
        rt::StatusReport st;
        fill(st);
        mailbox_.respond_abort(st);
        aborts.fetch_add(1);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  void fill(rt::StatusReport& st) const {
    st.state = fault_.load() ? rt::State::fault : state_;
    st.fault = fault_.load() ? rt::FaultCode::joint_limit : rt::FaultCode::none;
    if (fault_.load()) rt::copy_text(st.fault_reason, "joint 3 at 107.2 deg");
    st.tick = tick_;
    st.has_plan = store_.has_active();
    st.palm_valid = true;
    const auto p = palm();
    for (int a = 0; a < 3; ++a) st.measured_palm[a] = p[a];
    st.plan_step = remaining_ > 0 && store_.has_active() ? store_.active().plan.steps - remaining_ : -1;
    if (store_.has_active()) {
      st.plan_fingerprint = store_.active().plan_fingerprint;
      st.plan_steps = store_.active().plan.steps;
    }
    st.implausible_joint = 11;  // counters: distinct values the tests can recognise
    st.foreign_frames = 3;
  }
  // The palm: 1 mm beside the active plan's target (the SETUP point without a plan).
  std::array<double, 3> palm() const {
    if (!store_.has_active()) return robot::kSetupPalm;
    const auto& t = store_.active().plan.target;
    return {t[0] + 0.001, t[1], t[2]};
  }
  rt::Mailbox& mailbox_;
  rt::PlanStore& store_;
  int remaining_ = 0;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> fault_{false};
  rt::State state_ = rt::State::ready;
  std::uint64_t tick_ = 0;
};

}  // namespace lancio::test
