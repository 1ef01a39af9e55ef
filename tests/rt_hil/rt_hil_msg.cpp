// rt_hil_msg: raw command messages for the rt_hil rejection cases (common/command.hpp), what the `lancio` CLI
// would never send: uploads of plan bytes as they are (no local plan check), signed with any key and any
// sequence, kept in files and sent again (replays). A small C++ tool rather than a script: in the user-mode
// Linux guest an interpreter takes seconds to start.
//
//   rt_hil_msg make GROUP [GROUP ...], each GROUP one of
//       KEYFILE|- SEQ|now PLAN MSG   an upload of PLAN's bytes into MSG, signed with KEYFILE ('-': unsigned),
//                                    sequence SEQ ('now': wall-clock ns)
//       flip FILE OFFSET OUT         FILE with the byte at OFFSET inverted, into OUT
//   rt_hil_msg send (--unix PATH | --tcp HOST:PORT) MSG [MSG ...] [(--unix PATH | --tcp HOST:PORT) MSG ...]
//       each message on a new connection, in order, to the target named before it
//
// `send` prints one JSON line per message, from the result and the status report that follows it:
//   {"code": N, "code_name": "...", "reason": "...", "sequence": N, "plan_fingerprint": "..."|null,
//    "state": "...", "message": "MSG"}
// Answer tags are not checked (the key may be the wrong one on purpose). Exit 0 when every message was
// answered.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sodium.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iterator>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "lancio/common/command.hpp"

namespace {

using namespace lancio;

std::vector<std::uint8_t> read_all(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
void write_all(const std::string& path, std::span<const std::uint8_t> bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error(path + ": cannot write");
}

std::uint64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::uint64_t>(ts.tv_sec) * 1000000000ull + static_cast<std::uint64_t>(ts.tv_nsec);
}

std::vector<std::uint8_t> make_upload(const std::vector<std::uint8_t>& plan, const command::Key* key,
                                      std::uint64_t seq) {
  command::UploadView u;
  u.plan = plan;
  std::vector<std::uint8_t> payload(command::upload_size(plan.size(), command::ModelSource::none, 0));
  if (command::write_upload(u, payload) == 0) throw std::runtime_error("plan too large for an upload");
  command::Header h;
  h.type = command::Type::upload;
  h.flags = key ? command::kFlagSigned : 0;
  h.sequence = seq;
  h.payload_length = static_cast<std::uint32_t>(payload.size());
  std::vector<std::uint8_t> msg(command::message_size(h));
  if (command::write_message(h, payload, msg) == 0) throw std::runtime_error("cannot write the message");
  if (key) {
    const auto input = command::signing_input(msg);
    crypto_auth_hmacsha256(command::tag_of(msg).data(), input.data(), input.size(), key->data());
  }
  return msg;
}

int connect_to(const std::string& kind, const std::string& where) {
  if (kind == "unix") {
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    if (where.size() >= sizeof a.sun_path) throw std::runtime_error("socket path too long");
    std::memcpy(a.sun_path, where.data(), where.size());
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error("cannot connect to " + where + ": " + std::strerror(errno));
    return fd;
  }
  const auto colon = where.rfind(':');
  if (colon == std::string::npos) throw std::runtime_error("--tcp: expected HOST:PORT");
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(std::stoi(where.substr(colon + 1))));
  if (::inet_pton(AF_INET, where.substr(0, colon).c_str(), &a.sin_addr) != 1)
    throw std::runtime_error("--tcp: IPv4 HOST");
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
    throw std::runtime_error("cannot connect to " + where + ": " + std::strerror(errno));
  return fd;
}

void read_exact(int fd, std::uint8_t* p, std::size_t n) {
  std::size_t off = 0;
  while (off < n) {
    pollfd pfd{fd, POLLIN, 0};
    if (::poll(&pfd, 1, 10000) <= 0) throw std::runtime_error("no answer within 10 s");
    const ssize_t r = ::recv(fd, p + off, n - off, 0);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) throw std::runtime_error("connection closed by the controller");
    off += static_cast<std::size_t>(r);
  }
}

std::string json_text(std::string_view s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

// Sends one message, prints the JSON line of its answer.
void send_one(const std::string& kind, const std::string& where, const std::string& path) {
  const auto msg = read_all(path);
  const int fd = connect_to(kind, where);
  std::size_t off = 0;
  while (off < msg.size()) {
    const ssize_t w = ::send(fd, msg.data() + off, msg.size() - off, MSG_NOSIGNAL);
    if (w <= 0) throw std::runtime_error("send failed: " + std::string(std::strerror(errno)));
    off += static_cast<std::size_t>(w);
  }
  std::string line;
  for (;;) {
    std::vector<std::uint8_t> m(command::kHeaderBytes);
    read_exact(fd, m.data(), m.size());
    command::Header h;
    command::CommandError e;
    if (!command::parse_header(m, h, e))
      throw std::runtime_error("bad answer header: " + std::string(e.reason));
    m.resize(command::message_size(h));
    read_exact(fd, m.data() + command::kHeaderBytes, m.size() - command::kHeaderBytes);
    command::MessageView v;
    if (!command::parse_message(m, v, e)) throw std::runtime_error("bad answer: " + std::string(e.reason));
    if (h.type == command::Type::result) {
      command::ResultView r;
      if (!command::parse_result(v.payload, r, e))
        throw std::runtime_error("bad result: " + std::string(e.reason));
      line = "{\"code\": " + std::to_string(static_cast<int>(r.code)) +
             ", \"code_name\": " + json_text(command::to_string(r.code)) +
             ", \"reason\": " + json_text(r.reason) + ", \"sequence\": " + std::to_string(h.sequence);
    } else if (h.type == command::Type::status_report) {
      command::StatusInfo s;
      if (!command::parse_status(v.payload, s, e))
        throw std::runtime_error("bad status: " + std::string(e.reason));
      char fp[32];
      std::snprintf(fp, sizeof fp, "\"%016llx\"", static_cast<unsigned long long>(s.plan_fingerprint));
      line += std::string(", \"plan_fingerprint\": ") + (s.plan_fingerprint ? fp : "null") +
              ", \"state\": " + json_text(command::text_of(s.state_name)) +
              ", \"message\": " + json_text(path) + "}";
      std::printf("%s\n", line.c_str());
      std::fflush(stdout);
      ::close(fd);
      return;
    }
  }
}

int run(int argc, char** argv) {
  if (argc < 2) throw std::invalid_argument("usage");
  const std::string cmd = argv[1];
  std::vector<std::string> w(argv + 2, argv + argc);
  if (cmd == "make") {
    if (w.empty() || w.size() % 4 != 0) throw std::invalid_argument("make: groups of 4 words");
    for (std::size_t i = 0; i < w.size(); i += 4) {
      if (w[i] == "flip") {
        auto bytes = read_all(w[i + 1]);
        const std::size_t at = std::stoul(w[i + 2]);
        if (at >= bytes.size()) throw std::invalid_argument("flip: offset beyond the file");
        bytes[at] ^= 0xFF;
        write_all(w[i + 3], bytes);
        std::printf("{\"flipped\": %s, \"offset\": %zu}\n", json_text(w[i + 3]).c_str(), at);
        continue;
      }
      command::Key key{};
      const bool signed_msg = w[i] != "-";
      if (signed_msg) {
        const auto k = read_all(w[i]);
        command::CommandError e;
        if (!command::parse_key(k, key, e)) throw std::runtime_error(w[i] + ": " + std::string(e.reason));
      }
      const std::uint64_t seq = w[i + 1] == "now" ? now_ns() : std::stoull(w[i + 1]);
      write_all(w[i + 3], make_upload(read_all(w[i + 2]), signed_msg ? &key : nullptr, seq));
      std::printf("{\"message\": %s, \"sequence\": %llu, \"signed\": %s}\n", json_text(w[i + 3]).c_str(),
                  static_cast<unsigned long long>(seq), signed_msg ? "true" : "false");
    }
    return 0;
  }
  if (cmd == "send") {
    std::string kind, where;
    for (std::size_t i = 0; i < w.size(); ++i) {
      if (w[i] == "--unix" || w[i] == "--tcp") {
        if (i + 1 >= w.size()) throw std::invalid_argument(w[i] + " needs a value");
        kind = w[i].substr(2);
        where = w[++i];
        continue;
      }
      if (kind.empty()) throw std::invalid_argument("send: --unix or --tcp first");
      send_one(kind, where, w[i]);
    }
    return 0;
  }
  throw std::invalid_argument("usage");
}

}  // namespace

int main(int argc, char** argv) {
  if (sodium_init() < 0) {
    std::fprintf(stderr, "rt_hil_msg: libsodium failed to initialise\n");
    return 2;
  }
  try {
    return run(argc, argv);
  } catch (const std::invalid_argument& e) {
    std::fprintf(
        stderr,
        "rt_hil_msg: %s\nusage: rt_hil_msg make (KEYFILE|- SEQ|now PLAN MSG | flip FILE OFFSET OUT)...\n"
        "       rt_hil_msg send (--unix PATH | --tcp HOST:PORT) MSG... [...]\n",
        e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rt_hil_msg: %s\n", e.what());
    return 1;
  }
}
