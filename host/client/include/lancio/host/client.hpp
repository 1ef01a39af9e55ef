#pragma once
// lancio::host_client — the host side of the command protocol (common/command.hpp): connects to lancio-rt
// over its UNIX socket or over TCP with a key, signs every message (HMAC-SHA256, libsodium), numbers requests
// with a strictly increasing sequence, checks the answers (tag, echoed sequence) and reads the telemetry
// stream.
//
// Sequence numbers: max(wall-clock ns, last used + 1), the last used one persisted per key (under flock) in
// $XDG_STATE_HOME/lancio/sequence-<key id> (default ~/.local/state/lancio), so several `lancio` invocations,
// one after the other or at once, never reuse a number and a host whose clock steps back keeps counting up.
// Host only: allocates, throws.
#include <chrono>
#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "lancio/common/command.hpp"

namespace lancio::host {

// Cannot reach the controller (no socket, refused, closed, timed out). `lancio` exits with 3.
struct ConnectError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// The controller answered something this client cannot trust or parse (bad tag, wrong sequence). Exit 3.
struct ProtocolError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Reads a key file: 32 raw bytes or 64 hex characters, a regular file not accessible by others. Throws
// std::runtime_error naming the file and the problem.
command::Key load_key_file(const std::string& path);

// A short public id of a key (hex of 8 bytes of its BLAKE2b hash): names the sequence file, never the key.
std::string key_id(const command::Key& key);

// Strictly increasing sequence numbers for one key.
class SequenceSource {
 public:
  // state_dir "" = the default ($XDG_STATE_HOME/lancio or ~/.local/state/lancio); persist false = time only.
  explicit SequenceSource(std::optional<command::Key> key, std::string state_dir = "", bool persist = true);
  std::uint64_t next();
  const std::string& state_file() const { return file_; }

 private:
  std::string file_;
  std::uint64_t last_ = 0;
};

struct Endpoint {
  std::string unix_path = "/run/lancio/lancio-rt.sock";
  std::string tcp;  // "HOST:PORT" (TCP instead of the UNIX socket; needs a key)
  std::optional<command::Key> key;
  std::string state_dir;                    // for SequenceSource
  std::chrono::milliseconds timeout{5000};  // per answer
};

// The answer to one request: the result and the status report that follows it.
struct Answer {
  command::Type request = command::Type::status;
  command::ResultCode code = command::ResultCode::accepted;
  std::string reason;
  command::StatusInfo status;
  bool accepted() const { return code == command::ResultCode::accepted; }
};

class Connection {
 public:
  // Connects; throws ConnectError ("cannot connect to /run/lancio/lancio-rt.sock: No such file or
  // directory"). TCP without a key is refused here already (std::invalid_argument).
  explicit Connection(const Endpoint& endpoint);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Sends a request and waits for its result and status. Telemetry arriving meanwhile is kept for
  // next_telemetry(). Throws ConnectError / ProtocolError.
  Answer request(command::Type type, std::span<const std::uint8_t> payload = {});
  Answer upload(std::span<const std::uint8_t> plan, command::ModelSource source = command::ModelSource::none,
                std::span<const std::uint8_t> model = {}, std::uint64_t model_reference = 0);

  // The `counters` request: its answer (result and status, as `status`) and, when accepted, what the
  // controller dropped or refused since it started. A controller older than this request answers `malformed`
  // and closes the connection: ConnectError / ProtocolError then, as for any other failure.
  Answer counters(command::Counters& out);

  // After request(subscribe): the next telemetry record, or nullopt if none arrived within timeout.
  std::optional<command::TelemetrySample> next_telemetry(std::chrono::milliseconds timeout);

  std::uint64_t last_sequence() const { return last_sequence_; }

 private:
  struct Message {
    command::Header header;
    std::vector<std::uint8_t> bytes;
    std::span<const std::uint8_t> payload() const {
      return std::span<const std::uint8_t>(bytes).subspan(command::kHeaderBytes, header.payload_length);
    }
  };
  void send(command::Type type, std::uint64_t sequence, std::span<const std::uint8_t> payload);
  std::optional<Message> receive(std::chrono::milliseconds timeout);  // nullopt on timeout
  bool read_exact(std::uint8_t* p, std::size_t n, std::chrono::steady_clock::time_point deadline);

  int fd_ = -1;
  bool tcp_ = false;
  std::string where_;
  std::optional<command::Key> key_;
  SequenceSource sequences_;
  std::chrono::milliseconds timeout_;
  std::uint64_t last_sequence_ = 0;
  std::uint64_t stream_sequence_ = 0;
  std::vector<command::TelemetrySample> telemetry_;
};

// lancio-rt faulted while it was starting (discovery, configuration, the setup move).
struct StartupFault : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// One look at a lancio-rt that is starting, the readiness every launcher waits for (`lancio stack`, an
// experiment's own stack, `lancio status --wait-ready`): true once it answers and is up, i.e. ready, holding
// the setup posture, or already running a plan it was started with; false while it does not answer yet or is
// still booting, discovering or configuring (`note` says which). The status it saw goes to `status` when
// given. Throws StartupFault when it reports a fault ("lancio-rt faulted while starting: NAME: REASON"),
// ProtocolError when its answer cannot be trusted.
bool probe_up(const Endpoint& endpoint, std::string& note, command::StatusInfo* status = nullptr);

}  // namespace lancio::host
