#include "lancio/rt/command_server.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "lancio/rt/auth.hpp"

namespace lancio::rt {

namespace {

using command::ResultCode;
using command::Type;

std::string errno_text(int e) {
  return std::strerror(e);
}

// "commands[12][3]: velocity above the joint's limit"
std::string describe(std::string_view what, std::string_view field, std::string_view reason, int index,
                     int joint) {
  std::string s(what);
  s += ' ';
  s += field;
  char buf[32];
  if (index >= 0) s += (std::snprintf(buf, sizeof buf, "[%d]", index), buf);
  if (joint >= 0) s += (std::snprintf(buf, sizeof buf, "[%d]", joint), buf);
  s += ": ";
  s += reason;
  return s;
}

std::string hex64(std::uint64_t v) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, v);
  return buf;
}

RequestType request_type(Type t) {
  switch (t) {
    case Type::upload:
      return RequestType::upload;
    case Type::start:
      return RequestType::start;
    case Type::abort:
      return RequestType::abort;
    case Type::reset:
      return RequestType::reset;
    default:
      return RequestType::status;
  }
}

int open_unix_listener(const std::string& path, std::uint64_t& inode) {
  const std::string what = "command socket " + path + ": ";
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path) throw std::runtime_error(what + "path longer than 107 bytes");
  std::memcpy(addr.sun_path, path.data(), path.size());
  const auto dir = path.find_last_of('/') == std::string::npos
                       ? std::string(".")
                       : path.substr(0, std::max<std::size_t>(path.find_last_of('/'), 1));
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw std::runtime_error(what + "directory " + dir +
                             " does not exist (create it, e.g. systemd RuntimeDirectory=lancio)");
  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode))
      throw std::runtime_error(what + "exists and is not a socket; refusing to remove it");
    // A socket file: is a server still behind it?
    const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (probe < 0) throw std::runtime_error(what + "socket(): " + errno_text(errno));
    const int rc = ::connect(probe, reinterpret_cast<const sockaddr*>(&addr), sizeof addr);
    const int e = errno;
    ::close(probe);
    if (rc == 0) throw std::runtime_error(what + "another live server is listening on it");
    if (e != ECONNREFUSED && e != ENOENT)
      throw std::runtime_error(what + "cannot probe the existing socket: " + errno_text(e));
    if (::unlink(path.c_str()) != 0 && errno != ENOENT)
      throw std::runtime_error(what + "cannot remove the stale socket: " + errno_text(errno));
  }
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(what + "socket(): " + errno_text(errno));
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
    const int e = errno;
    ::close(fd);
    throw std::runtime_error(what + "bind(): " + errno_text(e));
  }
  // Mode 0660 whatever the umask. Nobody can connect before listen(), so there is no window at a wider mode.
  if (::chmod(path.c_str(), 0660) != 0 || ::stat(path.c_str(), &st) != 0) {
    const int e = errno;
    ::close(fd);
    ::unlink(path.c_str());
    throw std::runtime_error(what + "chmod 0660: " + errno_text(e));
  }
  inode = st.st_ino;
  if (::listen(fd, 16) != 0) {
    const int e = errno;
    ::close(fd);
    ::unlink(path.c_str());
    throw std::runtime_error(what + "listen(): " + errno_text(e));
  }
  return fd;
}

int open_tcp_listener(const std::string& full_spec, std::uint16_t& bound_port) {
  const std::string what = "TCP listen " + full_spec + ": ";
  // An optional "tcp:" prefix (lancio-rt's --listen tcp:HOST:PORT).
  const std::string spec = full_spec.rfind("tcp:", 0) == 0 ? full_spec.substr(4) : full_spec;
  std::string host, port;
  if (!spec.empty() && spec.front() == '[') {
    const auto close = spec.find("]:");
    if (close == std::string::npos) throw std::runtime_error(what + "expected [IPv6]:PORT");
    host = spec.substr(1, close - 1);
    port = spec.substr(close + 2);
  } else if (const auto colon = spec.rfind(':'); colon != std::string::npos) {
    host = spec.substr(0, colon);
    port = spec.substr(colon + 1);
  } else {
    port = spec;
  }
  if (port.empty() || !std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; }) ||
      port.size() > 5 || std::stoul(port) > 65535)
    throw std::runtime_error(what +
                             "port must be a number in 0..65535 (formats: PORT, HOST:PORT, [V6]:PORT)");
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* res = nullptr;
  if (const int rc = ::getaddrinfo(host.empty() ? nullptr : host.c_str(), port.c_str(), &hints, &res);
      rc != 0)
    throw std::runtime_error(what + gai_strerror(rc));
  int fd = -1;
  std::string last_error = "no address";
  for (addrinfo* ai = res; ai != nullptr; ai = ai->ai_next) {
    fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, ai->ai_protocol);
    if (fd < 0) {
      last_error = "socket(): " + errno_text(errno);
      continue;
    }
    const int one = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (::bind(fd, ai->ai_addr, ai->ai_addrlen) == 0 && ::listen(fd, 16) == 0) break;
    last_error = "bind/listen: " + errno_text(errno);
    ::close(fd);
    fd = -1;
  }
  ::freeaddrinfo(res);
  if (fd < 0) throw std::runtime_error(what + last_error);
  sockaddr_storage ss{};
  socklen_t len = sizeof ss;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&ss), &len);
  bound_port = ss.ss_family == AF_INET6 ? ntohs(reinterpret_cast<sockaddr_in6*>(&ss)->sin6_port)
                                        : ntohs(reinterpret_cast<sockaddr_in*>(&ss)->sin_port);
  return fd;
}

constexpr std::size_t kTelemetryQueueMax = 8192;
constexpr std::size_t kReadChunk = 64 * 1024;

}  // namespace

command::StatusInfo to_status_info(const StatusReport& s) {
  command::StatusInfo w;
  w.state = static_cast<std::uint8_t>(s.state);
  w.phase = static_cast<std::uint8_t>(s.phase);
  w.fault = static_cast<std::uint16_t>(s.fault);
  w.has_plan = s.has_plan;
  w.palm_valid = s.palm_valid;
  w.predicted_valid = s.predicted_valid;
  w.ball_known = s.ball_known;
  w.ball_state = s.ball_state;
  w.tick = s.tick;
  w.plan_step = s.plan_step;
  w.plan_steps = s.plan_steps;
  w.plan_fingerprint = s.plan_fingerprint;
  w.model_fingerprint = s.model_fingerprint;
  w.overruns = s.overruns;
  w.telemetry_drops = s.telemetry_drops;
  w.can_log_drops = s.can_log_drops;
  for (int a = 0; a < 3; ++a) {
    w.measured_palm[a] = s.measured_palm[a];
    w.predicted_palm[a] = s.predicted_palm[a];
    w.ball[a] = s.ball[a];
  }
  command::set_text(w.state_name, to_string(s.state));
  command::set_text(w.phase_name, to_string(s.phase));
  command::set_text(w.fault_name, to_string(s.fault));
  command::set_text(w.fault_reason,
                    std::string_view(s.fault_reason, ::strnlen(s.fault_reason, sizeof s.fault_reason)));
  return w;
}

command::TelemetrySample to_telemetry_sample(const TelemetryRecord& r, std::uint64_t dropped) {
  command::TelemetrySample t;
  t.tick = r.tick;
  t.time_ns = r.time_ns;
  t.plan_step = r.plan_step;
  t.flags = r.flags;
  t.state = r.state;
  t.phase = r.phase;
  t.fault = r.fault;
  t.ball_state = r.ball_state;
  t.dropped = dropped;
  t.commands = r.commands;
  t.joint_deg = r.joint_deg;
  t.measured_palm = r.measured_palm;
  t.predicted_palm = r.predicted_palm;
  t.plan_palm = r.plan_palm;
  t.ball = r.ball;
  t.correction = r.correction;
  t.reference = r.reference;
  return t;
}

struct CommandServer::Client {
  std::uint64_t id = 0;
  int fd = -1;
  bool tcp = false;
  std::vector<std::uint8_t> in;
  std::size_t in_len = 0;
  std::vector<std::uint8_t> out;
  std::size_t out_off = 0;
  bool closing = false;  // close once `out` is flushed (the stream's framing is lost)
  bool dead = false;     // close now
  // An authenticated request waiting for the mailbox.
  bool parked = false;
  std::vector<std::uint8_t> parked_message;
  std::chrono::steady_clock::time_point parked_deadline{};
  // Liveness: a client must send a complete authenticated message soon after it connects, then keep talking.
  std::chrono::steady_clock::time_point accepted_at{}, last_message{};
  bool authenticated =
      false;  // a complete message passed authentication (TCP: signed with the key) and parsed
  // An abort waiting for the loop's abort path.
  bool awaiting_abort = false;
  bool abort_posted = false;  // the abort in flight was posted after this one arrived
  std::uint64_t abort_sequence = 0;
  std::chrono::steady_clock::time_point abort_deadline{};
  // Telemetry stream.
  bool subscribed = false;
  std::uint8_t stream_version = 1;  // the telemetry layout it subscribed to (command.hpp)
  bool stream_signed = false;
  std::uint64_t stream_sequence = 0;
  std::uint64_t dropped = 0;
  std::size_t backlog() const { return out.size() - out_off; }
};

CommandServer::CommandServer(CommandServerConfig config, Mailbox& mailbox, PlanStore& store)
    : config_(std::move(config)),
      mailbox_(mailbox),
      store_(store),
      sequences_(config_.initial_sequence),
      cached_model_(std::make_unique<model::Model>()),
      candidate_model_(std::make_unique<model::Model>()) {}

CommandServer::~CommandServer() {
  stop();
}

std::string config_problem(const CommandServerConfig& c) {
  if (c.max_clients < 2 || c.max_clients > 1024)
    return "max_clients must be 2..1024, not " + std::to_string(c.max_clients);
  if (c.reserved_clients < 1 || c.reserved_clients >= c.max_clients)
    return "reserved_clients must be 1..max_clients - 1 (" + std::to_string(c.max_clients - 1) + "), not " +
           std::to_string(c.reserved_clients);
  if (c.first_message_timeout.count() <= 0) return "first_message_timeout must be > 0";
  if (c.idle_timeout.count() < 0) return "idle_timeout must be >= 0 (0: no limit)";
  return "";
}

void CommandServer::start() {
  if (running_.load()) return;
  if (const std::string problem = config_problem(config_); !problem.empty())
    throw std::runtime_error("command server: " + problem);
  if (config_.unix_path.empty() && config_.tcp_listen.empty())
    throw std::runtime_error("command server: neither a UNIX socket path nor a TCP listen address");
  if (!config_.tcp_listen.empty() && config_.key_path.empty())
    throw std::runtime_error(
        "command server: TCP needs a key file (--key): every TCP message is authenticated");
  if (!config_.key_path.empty()) {
    if (!auth::available())
      throw std::runtime_error(
          "command server: this lancio-rt was built without libsodium; keys and TCP are unavailable");
    key_ = auth::load_key_file(config_.key_path);
    have_key_ = true;
  }
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw std::runtime_error("command server: eventfd(): " + errno_text(errno));
  try {
    if (!config_.unix_path.empty()) {
      unix_fd_ = open_unix_listener(config_.unix_path, unix_inode_);
      unix_created_ = true;
    }
    if (!config_.tcp_listen.empty()) tcp_fd_ = open_tcp_listener(config_.tcp_listen, tcp_port_);
  } catch (...) {
    stop();
    throw;
  }
  stop_.store(false);
  running_.store(true);
  thread_ = std::thread([this] { run(); });
}

void CommandServer::stop() {
  stop_.store(true);
  if (thread_.joinable()) {
    wake();
    thread_.join();
  }
  running_.store(false);
  for (auto& c : clients_) ::close(c->fd);
  clients_.clear();
  subscribers_.store(0);
  if (unix_fd_ >= 0) ::close(unix_fd_);
  if (tcp_fd_ >= 0) ::close(tcp_fd_);
  if (wake_fd_ >= 0) ::close(wake_fd_);
  unix_fd_ = tcp_fd_ = wake_fd_ = -1;
  if (unix_created_) {
    struct stat st {};
    if (::lstat(config_.unix_path.c_str(), &st) == 0 && st.st_ino == unix_inode_)
      ::unlink(config_.unix_path.c_str());
    unix_created_ = false;
  }
}

CommandServerStats CommandServer::stats() const {
  std::lock_guard<std::mutex> lock(stats_mutex_);
  return stats_;
}

void CommandServer::wake() {
  if (wake_fd_ < 0) return;
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(wake_fd_, &one, sizeof one);
}

bool CommandServer::publish(std::span<const TelemetryRecord> records) {
  if (subscribers_.load(std::memory_order_relaxed) == 0 || records.empty()) return true;
  {
    std::lock_guard<std::mutex> lock(telemetry_mutex_);
    const std::size_t room = kTelemetryQueueMax - std::min(kTelemetryQueueMax, telemetry_queue_.size());
    const std::size_t n = std::min(room, records.size());
    telemetry_queue_.insert(telemetry_queue_.end(), records.begin(),
                            records.begin() + static_cast<std::ptrdiff_t>(n));
    telemetry_queue_dropped_ += records.size() - n;
  }
  wake();
  return true;
}

void CommandServer::run() {
  std::vector<pollfd> fds;
  while (!stop_.load()) {
    fds.clear();
    fds.push_back({wake_fd_, POLLIN, 0});
    fds.push_back({unix_fd_, static_cast<short>(unix_fd_ >= 0 ? POLLIN : 0), 0});
    fds.push_back({tcp_fd_, static_cast<short>(tcp_fd_ >= 0 ? POLLIN : 0), 0});
    bool waiting = pending_.active || abort_in_flight_;
    for (auto& c : clients_) {
      short ev = 0;
      if (!c->parked && !c->closing) ev |= POLLIN;
      if (c->backlog() > 0) ev |= POLLOUT;
      waiting = waiting || c->parked || c->awaiting_abort;
      fds.push_back({c->fd, ev, 0});
    }
    // While the loop has a request (or one waits for the mailbox), look at the mailbox every millisecond.
    const int timeout_ms = waiting ? 1 : 200;
    const int n = ::poll(fds.data(), fds.size(), timeout_ms);
    if (n < 0 && errno != EINTR) break;
    if (stop_.load()) break;
    if (n > 0 && (fds[0].revents & POLLIN)) {
      std::uint64_t v;
      [[maybe_unused]] const ssize_t r = ::read(wake_fd_, &v, sizeof v);
    }
    if (n > 0 && unix_fd_ >= 0 && (fds[1].revents & POLLIN)) accept_clients(unix_fd_, false);
    if (n > 0 && tcp_fd_ >= 0 && (fds[2].revents & POLLIN)) accept_clients(tcp_fd_, true);
    // Clients (only those that were polled: accept_clients may have appended new ones).
    const std::size_t polled = fds.size() - 3;
    for (std::size_t i = 0; i < polled && i < clients_.size(); ++i) {
      Client& c = *clients_[i];
      const short re = fds[3 + i].revents;
      if (re & (POLLERR | POLLNVAL)) c.dead = true;
      // Hung up while its request waits, or while we still owe it bytes: nobody will read the answer.
      if ((re & POLLHUP) && !(re & POLLIN) && (c.parked || c.awaiting_abort || c.closing)) c.dead = true;
      if (!c.dead && (re & (POLLIN | POLLHUP))) read_client(c);
      if (!c.dead && (re & POLLOUT)) write_client(c);
    }
    handle_aborts();
    finish_pending();
    for (auto& c : clients_)
      if (c->parked && !c->dead) dispatch(*c);
    flush_telemetry();
    expire_clients();
    // Drop closed clients.
    for (auto it = clients_.begin(); it != clients_.end();) {
      Client& c = **it;
      if (c.closing && c.backlog() == 0) c.dead = true;
      if (c.dead) {
        if (c.subscribed) subscribers_.fetch_sub(1);
        if (pending_.active && pending_.client_id == c.id) pending_.client_id = 0;
        ::close(c.fd);
        it = clients_.erase(it);
      } else {
        ++it;
      }
    }
  }
}

bool CommandServer::evictable(const Client& c) const {
  return !c.dead && !c.parked && !c.awaiting_abort && !c.subscribed &&
         !(pending_.active && pending_.client_id == c.id);
}

bool CommandServer::make_room(bool tcp) {
  int live = 0, unauthenticated_tcp = 0;
  for (const auto& c : clients_) {
    if (c->dead) continue;
    ++live;
    if (c->tcp && !c->authenticated) ++unauthenticated_tcp;
  }
  // The oldest client of one kind that may be displaced (accepted_at for the silent, last_message for the
  // idle).
  auto oldest = [&](auto&& kind) -> Client* {
    Client* pick = nullptr;
    for (auto& c : clients_) {
      if (!evictable(*c) || !kind(*c)) continue;
      const auto since = c->authenticated ? c->last_message : c->accepted_at;
      const auto pick_since =
          pick == nullptr ? since : (pick->authenticated ? pick->last_message : pick->accepted_at);
      if (pick == nullptr || since < pick_since) pick = c.get();
    }
    return pick;
  };
  auto evict = [&](Client* c) {
    if (c == nullptr) return false;
    c->dead = true;
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.clients_evicted;
    return true;
  };
  auto unauthenticated_tcp_client = [](const Client& c) { return c.tcp && !c.authenticated; };
  if (tcp && unauthenticated_tcp >= config_.max_clients - config_.reserved_clients) {
    // Unauthenticated TCP clients never take the reserved room: the newcomer displaces the oldest of them.
    if (!evict(oldest(unauthenticated_tcp_client))) return false;
    --live;
  }
  if (live < config_.max_clients) return true;
  if (evict(oldest(unauthenticated_tcp_client))) return true;
  if (tcp) return false;  // a new TCP client is not authenticated yet: it displaces no one else
  if (evict(oldest([](const Client& c) { return !c.authenticated; }))) return true;
  return evict(oldest([](const Client&) { return true; }));
}

void CommandServer::expire_clients() {
  const auto now = std::chrono::steady_clock::now();
  std::uint64_t dropped = 0;
  for (auto& c : clients_) {
    if (c->dead) continue;
    const bool silent = !c->authenticated && now - c->accepted_at > config_.first_message_timeout;
    const bool idle = c->authenticated && config_.idle_timeout.count() > 0 && evictable(*c) &&
                      now - c->last_message > config_.idle_timeout;
    if (silent || idle) {
      c->dead = true;
      ++dropped;
    }
  }
  if (dropped == 0) return;
  std::lock_guard<std::mutex> lock(stats_mutex_);
  stats_.clients_dropped += dropped;
}

void CommandServer::handle_aborts() {
  if (abort_in_flight_) {
    StatusReport status;
    if (mailbox_.abort_answered(status)) {
      abort_in_flight_ = false;
      last_status_ = status;
      for (auto& c : clients_) {
        if (!c->awaiting_abort || !c->abort_posted || c->dead) continue;
        c->awaiting_abort = c->abort_posted = false;
        answer(*c, Type::abort, c->abort_sequence, ResultCode::accepted, "");
        send_status(*c, c->abort_sequence);
      }
    }
  }
  const auto now = std::chrono::steady_clock::now();
  bool waiting = false;
  for (auto& c : clients_) {
    if (!c->awaiting_abort || c->dead) continue;
    if (now >= c->abort_deadline) {
      c->awaiting_abort = c->abort_posted = false;
      answer(*c, Type::abort, c->abort_sequence, ResultCode::timeout,
             "the controller did not act on the abort within " +
                 std::to_string(config_.loop_timeout.count()) + " ms");
      send_status(*c, c->abort_sequence);
      continue;
    }
    waiting = waiting || !c->abort_posted;
  }
  // Aborts that arrived after the one in flight was posted get one of their own (it may have been handled
  // before they arrived).
  if (!waiting || abort_in_flight_ || !mailbox_.post_abort()) return;
  abort_in_flight_ = true;
  for (auto& c : clients_)
    if (c->awaiting_abort && !c->dead) c->abort_posted = true;
  std::lock_guard<std::mutex> lock(stats_mutex_);
  ++stats_.aborts;
}

void CommandServer::accept_clients(int listen_fd, bool tcp) {
  for (;;) {
    const int fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) return;  // EAGAIN, or a transient error: the listener stays
    if (!make_room(tcp)) {
      ::close(fd);
      std::lock_guard<std::mutex> lock(stats_mutex_);
      ++stats_.clients_refused;
      continue;
    }
    if (tcp) {
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    auto c = std::make_unique<Client>();
    c->id = next_client_id_++;
    c->fd = fd;
    c->tcp = tcp;
    c->accepted_at = c->last_message = std::chrono::steady_clock::now();
    c->in.resize(kReadChunk);
    clients_.push_back(std::move(c));
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.connections;
  }
}

void CommandServer::read_client(Client& c) {
  for (;;) {
    if (c.parked || c.closing || c.dead) return;
    // Process every whole message already buffered.
    command::CommandError error;
    const std::size_t need =
        command::needed_bytes(std::span<const std::uint8_t>(c.in.data(), c.in_len), error);
    if (need == 0) {
      // The header is unusable: answer once, then close (the stream's framing is lost).
      answer(c, Type::status, 0, ResultCode::malformed,
             std::string(error.field) + ": " + std::string(error.reason));
      c.closing = true;
      return;
    }
    if (c.in_len >= need) {
      handle_message(c, std::span<const std::uint8_t>(c.in.data(), need));
      std::memmove(c.in.data(), c.in.data() + need, c.in_len - need);
      c.in_len -= need;
      continue;
    }
    if (c.in.size() < need) c.in.resize(need);
    const ssize_t r = ::recv(c.fd, c.in.data() + c.in_len, c.in.size() - c.in_len, 0);
    if (r > 0) {
      c.in_len += static_cast<std::size_t>(r);
      continue;
    }
    if (r == 0) {
      c.dead = true;  // peer closed
      return;
    }
    if (errno == EINTR) continue;
    if (errno != EAGAIN && errno != EWOULDBLOCK) c.dead = true;
    return;
  }
}

void CommandServer::write_client(Client& c) {
  while (c.backlog() > 0) {
    const ssize_t w = ::send(c.fd, c.out.data() + c.out_off, c.backlog(), MSG_NOSIGNAL);
    if (w > 0) {
      c.out_off += static_cast<std::size_t>(w);
      continue;
    }
    if (w < 0 && errno == EINTR) continue;
    if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
    c.dead = true;
    return;
  }
  if (c.out_off == c.out.size()) {
    c.out.clear();
    c.out_off = 0;
  } else if (c.out_off > (1u << 20)) {
    c.out.erase(c.out.begin(), c.out.begin() + static_cast<std::ptrdiff_t>(c.out_off));
    c.out_off = 0;
  }
}

void CommandServer::send_message(Client& c, Type type, std::uint64_t sequence,
                                 std::span<const std::uint8_t> payload) {
  command::Header h;
  h.type = type;
  h.sequence = sequence;
  h.payload_length = static_cast<std::uint32_t>(payload.size());
  // TCP: always signed. UNIX: signed when the server has a key (a client that holds it can check).
  h.flags = (have_key_ && (c.tcp || c.stream_signed)) ? command::kFlagSigned : 0;
  const std::size_t size = command::message_size(h);
  const std::size_t at = c.out.size();
  c.out.resize(at + size);
  const std::span<std::uint8_t> msg(c.out.data() + at, size);
  command::write_message(h, payload, msg);
  if (h.is_signed()) auth::sign(key_, command::signing_input(msg), command::tag_of(msg));
  write_client(c);
}

void CommandServer::answer(Client& c, Type request, std::uint64_t sequence, ResultCode code,
                           std::string_view reason) {
  std::array<std::uint8_t, 4 + command::kMaxReasonBytes> buf{};
  const std::size_t n = command::write_result(request, code, reason, buf);
  send_message(c, Type::result, sequence, std::span<const std::uint8_t>(buf.data(), n));
  if (code != ResultCode::accepted) {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.rejected;
    if (code == ResultCode::unauthenticated) ++stats_.unauthenticated;
    if (code == ResultCode::replayed) ++stats_.replayed;
  }
}

void CommandServer::send_counters(Client& c, std::uint64_t sequence) {
  command::Counters k;
  k.implausible_joint = last_status_.implausible_joint;
  k.implausible_palm = last_status_.implausible_palm;
  k.unconfirmed_status = last_status_.unconfirmed_status;
  k.foreign_frames = last_status_.foreign_frames;
  k.resent_commands = last_status_.resent_commands;
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    k.clients_dropped = stats_.clients_dropped;
    k.clients_evicted = stats_.clients_evicted;
    k.clients_refused = stats_.clients_refused;
  }
  std::array<std::uint8_t, command::kCountersBytes> buf{};
  command::write_counters(k, buf);
  send_message(c, Type::counters_report, sequence, buf);
}

void CommandServer::send_status(Client& c, std::uint64_t sequence) {
  std::array<std::uint8_t, command::kStatusBytes> buf{};
  command::write_status(to_status_info(last_status_), buf);
  send_message(c, Type::status_report, sequence, buf);
}

void CommandServer::handle_message(Client& c, std::span<const std::uint8_t> bytes) {
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.messages;
  }
  command::Header h;
  command::CommandError error;
  if (!command::parse_header(bytes, h, error)) {  // needed_bytes() checked it already
    answer(c, Type::status, 0, ResultCode::malformed,
           std::string(error.field) + ": " + std::string(error.reason));
    c.closing = true;
    return;
  }
  const Type answered = command::is_request(h.type) ? h.type : Type::status;
  // Which way the answers go: signed on TCP, and on UNIX when the request was signed.
  c.stream_signed = c.stream_signed || h.is_signed();
  auto refuse = [&](ResultCode code, std::string_view reason) {
    answer(c, answered, h.sequence, code, reason);
    send_status(c, h.sequence);
  };
  // 1. Authentication, before looking at the payload.
  if (h.is_signed()) {
    if (!have_key_) return refuse(ResultCode::unauthenticated, "signed message, but this server has no key");
    const auto input = bytes.first(command::kHeaderBytes + h.payload_length);
    const auto tag = bytes.last(command::kTagBytes);
    if (!auth::verify(key_, input, tag)) return refuse(ResultCode::unauthenticated, "wrong HMAC tag");
    const std::uint64_t last = sequences_.last();
    if (!sequences_.accept(h.sequence))
      return refuse(ResultCode::replayed, "replayed sequence: " + std::to_string(h.sequence) +
                                              " is not above the last seen " + std::to_string(last));
  } else if (c.tcp) {
    return refuse(ResultCode::unauthenticated, "unsigned message: TCP needs an HMAC-SHA256 tag (a key)");
  }
  // 2. The whole message's layout.
  command::MessageView m;
  if (!command::parse_message(bytes, m, error))
    return refuse(ResultCode::malformed, std::string(error.field) + ": " + std::string(error.reason));
  if (!command::is_request(h.type)) return refuse(ResultCode::unsupported, "the server takes requests only");
  c.authenticated = true;
  c.last_message = std::chrono::steady_clock::now();
  // 3. Requests.
  if (h.type == Type::abort) {  // the abort path: never behind another request
    c.awaiting_abort = true;
    c.abort_posted = false;
    c.abort_sequence = h.sequence;
    c.abort_deadline = c.last_message + config_.loop_timeout;
    handle_aborts();
    return;
  }
  if (h.type == Type::subscribe) {
    std::uint8_t version = 1;
    (void)command::parse_subscribe(m.payload, version, error);  // parse_message checked it
    if (!c.subscribed) subscribers_.fetch_add(1);
    c.subscribed = true;
    c.stream_version = version;
    c.stream_sequence = h.sequence;
    answer(c, h.type, h.sequence, ResultCode::accepted, "");
    send_status(c, h.sequence);
    return;
  }
  c.parked = true;
  c.parked_message.assign(bytes.begin(), bytes.end());
  c.parked_deadline = std::chrono::steady_clock::now() + config_.loop_timeout;
  dispatch(c);
}

bool CommandServer::dispatch(Client& c) {
  const auto bytes = std::span<const std::uint8_t>(c.parked_message);
  command::MessageView m;
  command::CommandError error;
  if (!command::parse_message(bytes, m, error)) {  // checked when it arrived
    c.parked = false;
    return true;
  }
  const std::uint64_t seq = m.header.sequence;
  const Type type = m.header.type;
  auto done = [&](ResultCode code, std::string_view reason) {
    c.parked = false;
    c.parked_message.clear();
    answer(c, type, seq, code, reason);
    send_status(c, seq);
    return true;
  };
  if (pending_.active || mailbox_.pending()) {
    if (std::chrono::steady_clock::now() < c.parked_deadline) return false;
    return done(ResultCode::timeout, "the controller has not answered an earlier request");
  }

  Request request;
  request.type = request_type(type);
  request.id = next_request_id_++;
  bool model_inline = false;
  std::uint64_t candidate_fingerprint = 0;
  if (type == Type::upload) {
    command::UploadView u;
    if (!command::parse_upload(m.payload, u, error))
      return done(ResultCode::malformed, std::string(error.field) + ": " + std::string(error.reason));
    LoadedPlan* slot = store_.acquire_staged();
    if (slot == nullptr) return done(ResultCode::busy, "an earlier upload is still with the controller");
    plan::PlanError pe;
    if (!plan::parse(u.plan, slot->plan, pe)) {
      store_.release_staged();
      return done(ResultCode::invalid_plan, describe("plan", pe.field, pe.reason, pe.index, pe.joint));
    }
    if (!plan::validate(slot->plan, config_.limits, pe)) {
      store_.release_staged();
      return done(ResultCode::invalid_plan, describe("plan", pe.field, pe.reason, pe.index, pe.joint));
    }
    const std::uint64_t wanted = slot->plan.model_fingerprint;
    slot->has_model = false;
    if (u.model_source == command::ModelSource::inline_bytes) {
      model::ModelError me;
      if (!model::parse(u.model, *candidate_model_, me)) {
        store_.release_staged();
        return done(ResultCode::invalid_model, describe("model", me.field, me.reason, me.index, -1));
      }
      candidate_fingerprint =
          model::fingerprint(*candidate_model_);  // the model's: an attachment is not part of it
      if (candidate_fingerprint != wanted) {
        store_.release_staged();
        return done(ResultCode::invalid_model, "model fingerprint " + hex64(candidate_fingerprint) +
                                                   " does not match the plan's model_fingerprint " +
                                                   hex64(wanted));
      }
      slot->model = *candidate_model_;
      slot->has_model = true;
      model_inline = true;
    } else if (u.model_source == command::ModelSource::reference) {
      if (u.model_reference != wanted) {
        store_.release_staged();
        return done(ResultCode::invalid_model, "model reference " + hex64(u.model_reference) +
                                                   " does not match the plan's model_fingerprint " +
                                                   hex64(wanted));
      }
      if (!have_cached_model_ || cached_model_fingerprint_ != u.model_reference) {
        store_.release_staged();
        return done(ResultCode::invalid_model,
                    "no model " + hex64(u.model_reference) + " on the controller: upload it with the plan");
      }
      slot->model = *cached_model_;
      slot->has_model = true;
    }
    if (slot->has_model && slot->model.dt_us != slot->plan.dt_us) {
      store_.release_staged();
      return done(ResultCode::invalid_model, "the model's step (dt_us) differs from the plan's");
    }
    slot->plan_fingerprint = plan_fingerprint(u.plan);
    // The rest of the loop's checks and the predictor's binding, here rather than on the loop; a refusal
    // found here is the loop's answer (after its own state checks).
    prepare_upload(*slot, config_.limits);
  }
  if (!mailbox_.post(request)) {
    if (type == Type::upload) store_.release_staged();
    return done(ResultCode::busy, "the controller is handling another request");
  }
  c.parked = false;
  c.parked_message.clear();
  pending_.active = true;
  pending_.client_id = c.id;
  pending_.type = type;
  pending_.sequence = seq;
  pending_.request_id = request.id;
  pending_.model_inline = model_inline;
  pending_.deadline = std::chrono::steady_clock::now() + config_.loop_timeout;
  if (model_inline) cached_model_fingerprint_candidate_ = candidate_fingerprint;
  finish_pending();
  return true;
}

void CommandServer::finish_pending() {
  if (!pending_.active) return;
  Response response;
  if (mailbox_.take_response(response)) {
    pending_.active = false;
    last_status_ = response.status;
    if (response.accepted && pending_.model_inline) {
      std::swap(cached_model_, candidate_model_);
      cached_model_fingerprint_ = cached_model_fingerprint_candidate_;
      have_cached_model_ = true;
    }
    for (auto& c : clients_) {
      if (c->id != pending_.client_id || c->dead) continue;
      const std::string_view reason(response.reason, ::strnlen(response.reason, sizeof response.reason));
      answer(*c, pending_.type, pending_.sequence,
             response.accepted ? ResultCode::accepted : ResultCode::refused,
             response.accepted ? std::string_view{}
                               : (reason.empty() ? std::string_view("refused by the controller") : reason));
      send_status(*c, pending_.sequence);
      if (pending_.type == Type::counters) send_counters(*c, pending_.sequence);
    }
    return;
  }
  if (pending_.client_id != 0 && std::chrono::steady_clock::now() >= pending_.deadline) {
    // Answer the client; keep waiting for the loop's (now unwanted) answer before posting anything else.
    for (auto& c : clients_) {
      if (c->id != pending_.client_id || c->dead) continue;
      answer(*c, pending_.type, pending_.sequence, ResultCode::timeout,
             "the controller did not answer within " + std::to_string(config_.loop_timeout.count()) + " ms");
      send_status(*c, pending_.sequence);
    }
    pending_.client_id = 0;
  }
}

void CommandServer::flush_telemetry() {
  std::uint64_t queue_dropped = 0;
  {
    std::lock_guard<std::mutex> lock(telemetry_mutex_);
    telemetry_batch_.swap(telemetry_queue_);
    queue_dropped = telemetry_queue_dropped_;
    telemetry_queue_dropped_ = 0;
  }
  if (telemetry_batch_.empty() && queue_dropped == 0) return;
  std::uint64_t sent = 0, dropped = 0;
  std::array<std::uint8_t, command::kTelemetryBytes> buf{};
  for (auto& c : clients_) {
    if (!c->subscribed || c->dead) continue;
    c->dropped += queue_dropped;
    for (const auto& r : telemetry_batch_) {
      if (c->backlog() > config_.telemetry_backlog_bytes) {
        ++c->dropped;
        ++dropped;
        continue;
      }
      const std::size_t n =
          command::write_telemetry(to_telemetry_sample(r, c->dropped), buf, c->stream_version);
      send_message(*c, Type::telemetry, ++c->stream_sequence, std::span<const std::uint8_t>(buf.data(), n));
      ++sent;
      if (c->dead) break;
    }
  }
  telemetry_batch_.clear();
  std::lock_guard<std::mutex> lock(stats_mutex_);
  stats_.telemetry_sent += sent;
  stats_.telemetry_dropped += dropped + queue_dropped;
}

}  // namespace lancio::rt
