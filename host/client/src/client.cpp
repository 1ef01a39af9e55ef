#include "lancio/host/client.hpp"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sodium.h>
#include <sys/file.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>

namespace lancio::host {

namespace {

std::string errno_text(int e) {
  return std::strerror(e);
}

std::uint64_t wall_clock_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::uint64_t>(ts.tv_sec) * 1000000000ull + static_cast<std::uint64_t>(ts.tv_nsec);
}

void ensure_sodium() {
  if (sodium_init() < 0) throw std::runtime_error("libsodium failed to initialise");
}

std::string default_state_dir() {
  if (const char* x = std::getenv("XDG_STATE_HOME"); x && *x) return std::string(x) + "/lancio";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.local/state/lancio";
  return {};
}

}  // namespace

command::Key load_key_file(const std::string& path) {
  const std::string what = "key file " + path + ": ";
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(what + "cannot open: " + errno_text(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw std::runtime_error(what + "is not a regular file");
  }
  if (const auto problem = command::key_mode_problem(static_cast<std::uint32_t>(st.st_mode));
      !problem.empty()) {
    ::close(fd);
    throw std::runtime_error(what + std::string(problem));
  }
  std::uint8_t buf[256];
  std::size_t n = 0;
  while (n < sizeof buf) {
    const ssize_t r = ::read(fd, buf + n, sizeof buf - n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    n += static_cast<std::size_t>(r);
  }
  ::close(fd);
  command::Key key{};
  command::CommandError error;
  const bool ok = command::parse_key(std::span<const std::uint8_t>(buf, n), key, error);
  ensure_sodium();
  sodium_memzero(buf, sizeof buf);
  if (!ok) throw std::runtime_error(what + std::string(error.reason));
  return key;
}

std::string key_id(const command::Key& key) {
  ensure_sodium();
  std::uint8_t h[16];
  crypto_generichash(h, sizeof h, key.data(), key.size(), nullptr, 0);
  static const char* hex = "0123456789abcdef";
  std::string s;
  for (int i = 0; i < 8; ++i) {
    s += hex[h[i] >> 4];
    s += hex[h[i] & 15];
  }
  return s;
}

SequenceSource::SequenceSource(std::optional<command::Key> key, std::string state_dir, bool persist) {
  if (!key || !persist) return;
  if (state_dir.empty()) state_dir = default_state_dir();
  if (state_dir.empty()) return;
  std::error_code ec;
  std::filesystem::create_directories(state_dir, ec);
  if (ec) return;  // time-based only
  file_ = state_dir + "/sequence-" + key_id(*key);
}

std::uint64_t SequenceSource::next() {
  std::uint64_t seq = std::max(wall_clock_ns(), last_ + 1);
  if (!file_.empty()) {
    const int fd = ::open(file_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (fd >= 0) {
      ::flock(fd, LOCK_EX);
      char buf[32] = {};
      const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
      if (n > 0) {
        const std::uint64_t stored = std::strtoull(buf, nullptr, 10);
        if (stored >= seq) seq = stored + 1;
      }
      const int len = std::snprintf(buf, sizeof buf, "%llu\n", static_cast<unsigned long long>(seq));
      if (::ftruncate(fd, 0) == 0) {
        [[maybe_unused]] const ssize_t w = ::pwrite(fd, buf, static_cast<std::size_t>(len), 0);
      }
      ::flock(fd, LOCK_UN);
      ::close(fd);
    }
  }
  last_ = seq;
  return seq;
}

Connection::Connection(const Endpoint& e)
    : tcp_(!e.tcp.empty()), key_(e.key), sequences_(e.key, e.state_dir), timeout_(e.timeout) {
  if (key_) ensure_sodium();
  if (tcp_) {
    if (!key_) throw std::invalid_argument("TCP needs a key file (--key): every TCP message is signed");
    where_ = e.tcp;
    std::string host = e.tcp.rfind("tcp:", 0) == 0 ? e.tcp.substr(4) : e.tcp, port;
    if (!host.empty() && host.front() == '[') {
      const auto close = host.find("]:");
      if (close == std::string::npos) throw std::invalid_argument("--tcp: expected HOST:PORT or [V6]:PORT");
      port = host.substr(close + 2);
      host = host.substr(1, close - 1);
    } else {
      const auto colon = host.rfind(':');
      if (colon == std::string::npos) throw std::invalid_argument("--tcp: expected HOST:PORT");
      port = host.substr(colon + 1);
      host = host.substr(0, colon);
    }
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* res = nullptr;
    if (const int rc = ::getaddrinfo(host.empty() ? "localhost" : host.c_str(), port.c_str(), &hints, &res);
        rc != 0)
      throw ConnectError("cannot connect to " + where_ + ": " + gai_strerror(rc));
    std::string last = "no address";
    for (addrinfo* ai = res; ai; ai = ai->ai_next) {
      fd_ = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
      if (fd_ < 0) continue;
      if (::connect(fd_, ai->ai_addr, ai->ai_addrlen) == 0) break;
      last = errno_text(errno);
      ::close(fd_);
      fd_ = -1;
    }
    ::freeaddrinfo(res);
    if (fd_ < 0) throw ConnectError("cannot connect to " + where_ + ": " + last);
    const int one = 1;
    ::setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  } else {
    where_ = e.unix_path;
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    if (e.unix_path.size() >= sizeof a.sun_path)
      throw std::invalid_argument("socket path too long: " + e.unix_path);
    std::memcpy(a.sun_path, e.unix_path.data(), e.unix_path.size());
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      const int err = errno;
      if (fd_ >= 0) ::close(fd_);
      fd_ = -1;
      throw ConnectError("cannot connect to " + where_ + ": " + errno_text(err) +
                         (err == EACCES ? " (is this user in the socket's group?)" : ""));
    }
  }
}

Connection::~Connection() {
  if (fd_ >= 0) ::close(fd_);
}

void Connection::send(command::Type type, std::uint64_t sequence, std::span<const std::uint8_t> payload) {
  command::Header h;
  h.type = type;
  h.sequence = sequence;
  h.payload_length = static_cast<std::uint32_t>(payload.size());
  h.flags = key_ ? command::kFlagSigned : 0;
  std::vector<std::uint8_t> msg(command::message_size(h));
  if (command::write_message(h, payload, msg) == 0) throw std::invalid_argument("message too large");
  if (key_) {
    const auto input = command::signing_input(msg);
    crypto_auth_hmacsha256(command::tag_of(msg).data(), input.data(), input.size(), key_->data());
  }
  std::size_t off = 0;
  while (off < msg.size()) {
    const ssize_t w = ::send(fd_, msg.data() + off, msg.size() - off, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) throw ConnectError("connection to " + where_ + " lost while sending: " + errno_text(errno));
    off += static_cast<std::size_t>(w);
  }
}

bool Connection::read_exact(std::uint8_t* p, std::size_t n, std::chrono::steady_clock::time_point deadline) {
  std::size_t off = 0;
  while (off < n) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      if (off == 0) return false;
      throw ConnectError("connection to " + where_ + ": timed out in the middle of a message");
    }
    pollfd pfd{fd_, POLLIN, 0};
    const int rc = ::poll(&pfd, 1, static_cast<int>(left.count()));
    if (rc < 0 && errno == EINTR) continue;
    if (rc == 0) continue;
    const ssize_t r = ::recv(fd_, p + off, n - off, 0);
    if (r < 0 && errno == EINTR) continue;
    if (r == 0) throw ConnectError("connection to " + where_ + " closed by the controller");
    if (r < 0) throw ConnectError("connection to " + where_ + ": " + errno_text(errno));
    off += static_cast<std::size_t>(r);
  }
  return true;
}

std::optional<Connection::Message> Connection::receive(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  Message m;
  m.bytes.resize(command::kHeaderBytes);
  if (!read_exact(m.bytes.data(), command::kHeaderBytes, deadline)) return std::nullopt;
  command::CommandError e;
  if (!command::parse_header(m.bytes, m.header, e))
    throw ProtocolError("bad message from " + where_ + ": " + std::string(e.field) + ": " +
                        std::string(e.reason));
  m.bytes.resize(command::message_size(m.header));
  // Once a header arrived, the rest follows at once.
  read_exact(m.bytes.data() + command::kHeaderBytes, m.bytes.size() - command::kHeaderBytes,
             std::max(deadline, std::chrono::steady_clock::now() + std::chrono::seconds(5)));
  command::MessageView v;
  if (!command::parse_message(m.bytes, v, e))
    throw ProtocolError("bad message from " + where_ + ": " + std::string(e.field) + ": " +
                        std::string(e.reason));
  if (v.header.is_signed()) {
    if (!key_) throw ProtocolError("the controller signs its answers but no key was given (--key)");
    if (crypto_auth_hmacsha256_verify(v.tag.data(), v.signing_input.data(), v.signing_input.size(),
                                      key_->data()) != 0)
      throw ProtocolError("answer from " + where_ + " has a wrong HMAC tag (another key?)");
  } else if (tcp_) {
    throw ProtocolError("unsigned answer over TCP from " + where_);
  }
  return m;
}

Answer Connection::request(command::Type type, std::span<const std::uint8_t> payload) {
  const std::uint64_t seq = sequences_.next();
  last_sequence_ = seq;
  send(type, seq, payload);
  Answer a;
  a.request = type;
  bool have_result = false;
  const auto deadline = std::chrono::steady_clock::now() + timeout_;
  for (;;) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    auto m = receive(std::max(left, std::chrono::milliseconds(1)));
    if (!m)
      throw ConnectError("no answer from " + where_ + " within " + std::to_string(timeout_.count()) + " ms");
    command::CommandError e;
    switch (m->header.type) {
      case command::Type::telemetry: {
        command::TelemetrySample t;
        if (command::parse_telemetry(m->payload(), t, e) && m->header.sequence > stream_sequence_) {
          stream_sequence_ = m->header.sequence;
          telemetry_.push_back(t);
        }
        continue;
      }
      case command::Type::result: {
        command::ResultView r;
        command::parse_result(m->payload(), r, e);
        // A malformed-header answer carries sequence 0; anything else must echo ours.
        if (m->header.sequence != seq &&
            !(m->header.sequence == 0 && r.code == command::ResultCode::malformed))
          throw ProtocolError("answer for sequence " + std::to_string(m->header.sequence) + ", expected " +
                              std::to_string(seq));
        a.code = r.code;
        a.reason = std::string(r.reason);
        have_result = true;
        continue;
      }
      case command::Type::status_report: {
        if (!have_result) throw ProtocolError("status report before the result");
        if (m->header.sequence != seq) throw ProtocolError("status for another request");
        command::parse_status(m->payload(), a.status, e);
        if (type == command::Type::subscribe) stream_sequence_ = seq;
        return a;
      }
      default:
        throw ProtocolError("unexpected message type from " + where_);
    }
  }
}

Answer Connection::upload(std::span<const std::uint8_t> plan, command::ModelSource source,
                          std::span<const std::uint8_t> model, std::uint64_t model_reference) {
  command::UploadView u;
  u.plan = plan;
  u.model_source = source;
  u.model = model;
  u.model_reference = model_reference;
  std::vector<std::uint8_t> payload(command::upload_size(plan.size(), source, model.size()));
  if (payload.size() > command::kMaxPayload || command::write_upload(u, payload) == 0)
    throw std::invalid_argument("plan and model are larger than a message can carry (1 MiB)");
  return request(command::Type::upload, payload);
}

Answer Connection::counters(command::Counters& out) {
  Answer a = request(command::Type::counters);
  if (!a.accepted()) return a;
  const auto deadline = std::chrono::steady_clock::now() + timeout_;
  for (;;) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    auto m = receive(std::max(left, std::chrono::milliseconds(1)));
    if (!m)
      throw ConnectError("no counters from " + where_ + " within " + std::to_string(timeout_.count()) +
                         " ms");
    command::CommandError e;
    if (m->header.type == command::Type::telemetry) {
      command::TelemetrySample t;
      if (command::parse_telemetry(m->payload(), t, e) && m->header.sequence > stream_sequence_) {
        stream_sequence_ = m->header.sequence;
        telemetry_.push_back(t);
      }
      continue;
    }
    if (m->header.type != command::Type::counters_report || m->header.sequence != last_sequence_)
      throw ProtocolError("expected the counters report from " + where_);
    if (!command::parse_counters(m->payload(), out, e))
      throw ProtocolError("bad counters report from " + where_ + ": " + std::string(e.reason));
    return a;
  }
}

std::optional<command::TelemetrySample> Connection::next_telemetry(std::chrono::milliseconds timeout) {
  if (!telemetry_.empty()) {
    auto t = telemetry_.front();
    telemetry_.erase(telemetry_.begin());
    return t;
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return std::nullopt;
    auto m = receive(left);
    if (!m) return std::nullopt;
    if (m->header.type != command::Type::telemetry) continue;
    if (m->header.sequence <= stream_sequence_)
      throw ProtocolError("telemetry stream sequence went backwards");
    stream_sequence_ = m->header.sequence;
    command::TelemetrySample t;
    command::CommandError e;
    if (command::parse_telemetry(m->payload(), t, e)) return t;
  }
}

bool probe_up(const Endpoint& endpoint, std::string& note, command::StatusInfo* status) {
  command::StatusInfo s;
  try {
    Connection c(endpoint);
    s = c.request(command::Type::status).status;
  } catch (const ConnectError& e) {
    note = e.what();
    return false;
  }
  if (status) *status = s;
  const std::string_view state = command::text_of(s.state_name);
  note = "state " + std::string(state);
  if (state == "fault")
    throw StartupFault("lancio-rt faulted while starting: " + std::string(command::text_of(s.fault_name)) +
                       ": " + std::string(command::text_of(s.fault_reason)));
  return state == "ready" || state == "holding" || state == "running";
}

}  // namespace lancio::host
