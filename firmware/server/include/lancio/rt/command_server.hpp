#pragma once
// lancio-rt's command server (firmware/README.md "server/"): one thread with poll() over the listening
// sockets and the clients. Messages are common/command.hpp's. A UNIX stream socket (mode 0660) by default;
// TCP only with a key, every TCP message signed (HMAC-SHA256) with a strictly increasing sequence per key
// (remembered across connections; replays and old sequences refused with "replayed sequence"). Requests reach
// the real-time loop only through rt::Mailbox and rt::PlanStore (lock-free, the loop never waits for this
// thread); at most one request is in flight, others wait their turn, except `abort`, which takes the
// mailbox's own abort path and never waits behind another request. Uploads are parsed, validated and prepared
// here (plan::parse, plan::validate with the controller's limits, model::parse, rt::prepare_upload: the model
// checked against the plan and the predictor bound) into the store's staged slot, so that the loop only swaps
// it in; anything refused leaves the active plan and the state untouched and is answered with the reason.
//
// Every request is answered with one `result`, then one `status_report` (the state the loop reported with its
// answer, or the latest state the server knows when the request was refused before reaching the loop).
// A `subscribe` turns the connection into a telemetry stream too (records fed in by publish()). A `counters`
// request is answered like `status`, then with one `counters_report`.
//
// Connections cannot lock anyone out: a client must send a complete, authenticated message (on TCP: signed
// with the key) within first_message_timeout, and then one at least every idle_timeout (subscribers, and
// clients waiting for an answer, excepted), or it is closed. TCP clients that have not authenticated yet may
// hold at most max_clients - reserved_clients connections; when the table is full, a new connection closes
// the oldest idle one it may displace (unauthenticated TCP first, then silent UNIX clients, then the longest
// idle) rather than being refused, so an operator's `lancio abort` always gets in.
//
// Not real-time: allocates (client buffers), makes system calls. Real-time safe parts: Mailbox, PlanStore.
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "lancio/common/command.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/telemetry.hpp"

namespace lancio::rt {

struct CommandServerConfig {
  std::string unix_path = "/run/lancio/lancio-rt.sock";  // "" = no UNIX socket
  std::string tcp_listen;  // "" = no TCP; [tcp:]PORT, :PORT, HOST:PORT or [V6]:PORT (port 0 = any free)
  std::string key_path;  // key file (32 raw bytes or 64 hex chars, not accessible by others); needed for TCP
  plan::PlanLimits limits;  // the controller's limits every uploaded plan is validated against
  std::chrono::milliseconds loop_timeout{2000};  // how long a request may wait for the loop's answer
  // Last sequence treated as seen at start. A server forgets its sequences when it restarts; the host signs
  // with wall-clock nanoseconds, so the app may pass its own wall clock here to refuse messages recorded
  // before the restart.
  std::uint64_t initial_sequence = 0;
  int max_clients = 32;      // connections at once
  int reserved_clients = 8;  // of those, never held by TCP clients that have not authenticated
  std::chrono::milliseconds first_message_timeout{5000};  // accept -> first complete authenticated message
  std::chrono::milliseconds idle_timeout{300000};         // between messages after that (0: no limit)
  std::size_t telemetry_backlog_bytes = 1u << 20;  // per client: beyond this, records are dropped (counted)
};

// Why a configuration cannot be used ("" if it can): max_clients 2..1024, reserved_clients 1..max_clients -
// 1, first_message_timeout > 0, idle_timeout >= 0. start() refuses such a configuration with this text.
std::string config_problem(const CommandServerConfig& config);

struct CommandServerStats {
  std::uint64_t connections = 0, messages = 0, rejected = 0, unauthenticated = 0, replayed = 0,
                telemetry_sent = 0, telemetry_dropped = 0;
  std::uint64_t clients_dropped = 0;  // closed for sending nothing in time (first message, idle)
  std::uint64_t clients_evicted = 0;  // idle clients closed to make room for a new connection
  std::uint64_t clients_refused = 0;  // new connections closed at once: no room, nobody to displace
  std::uint64_t aborts = 0;           // aborts handed to the loop's abort path
};

class CommandServer {
 public:
  // The mailbox and the store outlive the server. The server is the mailbox's only producer.
  CommandServer(CommandServerConfig config, Mailbox& mailbox, PlanStore& store);
  ~CommandServer();
  CommandServer(const CommandServer&) = delete;
  CommandServer& operator=(const CommandServer&) = delete;

  // Loads the key, opens the sockets and starts the thread. Throws std::runtime_error with a clear message:
  // TCP without a key, a bad key file, a socket path held by another live server, bind failures, ...
  void start();
  // Stops the thread, closes every socket and removes the UNIX socket file. Idempotent.
  void stop();
  bool running() const { return running_.load(); }

  // Telemetry fan-out: pass to TelemetryWriter::set_subscriber as
  //   writer.set_subscriber([&](auto records) { return server.publish(records); });
  // Any thread; never blocks for long (copies into a bounded queue and wakes the server thread).
  bool publish(std::span<const TelemetryRecord> records);

  // The bound TCP port (after start; 0 without TCP). For tests that listen on port 0.
  std::uint16_t tcp_port() const { return tcp_port_; }
  CommandServerStats stats() const;

 private:
  struct Client;
  void run();
  void accept_clients(int listen_fd, bool tcp);
  bool make_room(bool tcp);  // for a new connection: true if there is (now) room for it
  bool evictable(const Client& c) const;
  void expire_clients();
  void handle_aborts();
  void read_client(Client& c);
  void write_client(Client& c);
  void handle_message(Client& c, std::span<const std::uint8_t> bytes);
  bool dispatch(Client& c);  // the client's parked request: false while the mailbox is busy
  void finish_pending();
  void answer(Client& c, command::Type request, std::uint64_t sequence, command::ResultCode code,
              std::string_view reason);
  void send_message(Client& c, command::Type type, std::uint64_t sequence,
                    std::span<const std::uint8_t> payload);
  void send_status(Client& c, std::uint64_t sequence);
  void send_counters(Client& c, std::uint64_t sequence);
  void flush_telemetry();
  void wake();

  CommandServerConfig config_;
  Mailbox& mailbox_;
  PlanStore& store_;
  bool have_key_ = false;
  command::Key key_{};
  command::SequenceWindow sequences_;

  int unix_fd_ = -1, tcp_fd_ = -1, wake_fd_ = -1;
  bool unix_created_ = false;
  std::uint64_t unix_inode_ = 0;
  std::uint16_t tcp_port_ = 0;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> stop_{false};

  std::vector<std::unique_ptr<Client>> clients_;
  std::uint64_t next_client_id_ = 1;

  // The request in flight with the loop (at most one).
  struct Pending {
    bool active = false;
    std::uint64_t client_id = 0;  // 0: the client went away or the request timed out (answer discarded)
    command::Type type = command::Type::status;
    std::uint64_t sequence = 0;
    std::uint32_t request_id = 0;
    bool model_inline = false;  // commit candidate_model_ to the model cache when accepted
    std::chrono::steady_clock::time_point deadline{};
  } pending_;
  std::uint32_t next_request_id_ = 1;
  StatusReport last_status_{};
  bool abort_in_flight_ = false;  // posted on the mailbox's abort path, not yet answered

  // Models: the last inline model the loop accepted (for uploads that reference it) and the one in flight.
  std::unique_ptr<model::Model> cached_model_, candidate_model_;
  bool have_cached_model_ = false;
  std::uint64_t cached_model_fingerprint_ = 0;
  std::uint64_t cached_model_fingerprint_candidate_ = 0;

  // Telemetry queue from publish() (any thread) to the server thread.
  std::mutex telemetry_mutex_;
  std::vector<TelemetryRecord> telemetry_queue_;
  std::uint64_t telemetry_queue_dropped_ = 0;
  std::atomic<int> subscribers_{0};
  std::vector<TelemetryRecord> telemetry_batch_;

  mutable std::mutex stats_mutex_;
  CommandServerStats stats_;
};

// Converts the loop's status into the wire layout (names filled from the rt enums).
command::StatusInfo to_status_info(const StatusReport& status);
// Converts a telemetry record into the wire layout.
command::TelemetrySample to_telemetry_sample(const TelemetryRecord& record, std::uint64_t dropped);

}  // namespace lancio::rt
