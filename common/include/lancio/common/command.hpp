#pragma once
// The command message format between the host CLI (`lancio`) and lancio-rt's command server
// (firmware/README.md "server/"). Length-prefixed binary messages over a stream socket (UNIX or TCP),
// little-endian, versioned. Parsing never allocates, reads only the caller's bytes, names the field that is
// wrong, and is fuzzed (tests/fuzz/command_fuzz.cpp). The HMAC itself is computed by the server and the host
// with libsodium (crypto_auth_hmacsha256); this file only defines what is signed and the key file format.
//
// Message (version 1):
//   0  magic "LNCC"         4  version u16 (1)         6  type u8 (Type)         7  flags u8 (kFlagSigned)
//   8  sequence u64         16 payload_length u32 (<= kMaxPayload, and per type, see below)
//   20 reserved u32 (0)     24 payload [payload_length]
//   then, when flags has kFlagSigned: tag [32] = HMAC-SHA256(key, bytes 0 .. 24 + payload_length).
// On TCP every message is signed, both ways. A request's sequence is strictly increasing per key (the server
// refuses replayed or old sequences); a response echoes the sequence of the request it answers; the telemetry
// stream counts up from the subscribe request's sequence + 1. Request and response types differ (bit 7), so a
// request can never be reflected back as a valid response.
//
// Payloads:
//   upload     plan_length u32, plan bytes (common/plan format), model_source u8 (ModelSource), then
//              none: nothing | inline: the model bytes (common/model format), to the end | reference: u64
//              fingerprint of a model the controller already holds (model::fingerprint).
//   start, abort, status, reset, counters: empty.
//   subscribe  empty (the stream in telemetry version 1, as before version 2 existed) or version u8 (1 or 2):
//              the telemetry layout the subscriber wants (a controller older than version 2 answers
//              `malformed` to the one-byte form: subscribe again without it).
//   result     request u8 (the Type answered; status when the header itself was unreadable, sequence 0
//              then), code u8 (ResultCode, 0 = accepted), reason_length u16,
//              reason [reason_length <= kMaxReasonBytes] (printable ASCII, no NUL).
//   status_report  kStatusBytes, layout at StatusInfo below (answers `status`, and follows every `result`
//              of start/abort/reset/upload so the host sees the state the request left).
//   telemetry  kTelemetryBytesV1 or kTelemetryBytes (the subscribed version), layout at TelemetrySample below
//              (the stream after `subscribe`).
//   counters_report  kCountersBytes, layout at Counters below (follows the status_report that answers
//              `counters`).
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "lancio/common/robot.hpp"

namespace lancio::command {

inline constexpr std::array<char, 4> kMagic = {'L', 'N', 'C', 'C'};
inline constexpr std::uint16_t kVersion = 1;
inline constexpr std::size_t kHeaderBytes = 24;
inline constexpr std::size_t kTagBytes = 32;            // HMAC-SHA256
inline constexpr std::size_t kKeyBytes = 32;            // crypto_auth_hmacsha256_KEYBYTES
inline constexpr std::uint32_t kMaxPayload = 1u << 20;  // 1 MiB: a 1000-step plan plus an LSTM-128 model fit
inline constexpr std::size_t kMaxMessageBytes = kHeaderBytes + kMaxPayload + kTagBytes;
inline constexpr std::size_t kMaxReasonBytes = 256;
inline constexpr std::uint8_t kFlagSigned = 0x01;

enum class Type : std::uint8_t {
  // requests (host -> server)
  upload = 0x01,
  start = 0x02,
  abort = 0x03,
  status = 0x04,
  reset = 0x05,
  subscribe = 0x06,  // telemetry stream until the client disconnects
  counters = 0x07,   // like status, then a counters_report (a controller older than it answers `malformed`)
  // responses (server -> host)
  result = 0x81,
  status_report = 0x82,
  telemetry = 0x83,
  counters_report = 0x84,
};
constexpr bool is_request(Type t) {
  return (static_cast<std::uint8_t>(t) & 0x80) == 0;
}
std::string_view to_string(Type t);

enum class ModelSource : std::uint8_t { none = 0, inline_bytes = 1, reference = 2 };

// Why a request was refused (the text of the result says the details). Stable numbers.
enum class ResultCode : std::uint8_t {
  accepted = 0,
  malformed = 1,        // the message or its payload does not parse
  unauthenticated = 2,  // missing or wrong HMAC tag
  replayed = 3,         // sequence not above the last one seen for this key
  invalid_plan = 4,     // plan::parse or plan::validate refused the plan (limits, safety zone, CRC, ...)
  invalid_model = 5,    // model::parse refused the model, or it does not match the plan's fingerprint
  refused = 6,          // the controller refused (state, fault latched, no plan, ...)
  busy = 7,             // another request is being handled by the controller
  timeout = 8,          // the controller did not answer in time
  unsupported = 9,      // a message type the server does not take here (e.g. a response type)
};
std::string_view to_string(ResultCode c);

// What is wrong with a message: the field and a short reason (static strings, no allocation).
struct CommandError {
  std::string_view field;   // e.g. "magic", "payload_length", "plan_length", "reason"
  std::string_view reason;  // e.g. "exceeds 1 MiB"
};

struct Header {
  Type type = Type::status;
  std::uint8_t flags = 0;
  std::uint64_t sequence = 0;
  std::uint32_t payload_length = 0;
  bool is_signed() const { return (flags & kFlagSigned) != 0; }
};

// Total bytes of a message with this header (header + payload + tag if signed).
std::size_t message_size(const Header& header);

// Parses the first kHeaderBytes of bytes (more may follow): magic, version, known type, known flags,
// reserved zero, payload length within kMaxPayload and within what the type allows. Real-time safe.
bool parse_header(std::span<const std::uint8_t> bytes, Header& out, CommandError& error);

// For a stream reader: how many bytes the message at the front of `buffered` needs. Returns 0 and fills error
// if the header is bad; returns kHeaderBytes while fewer than kHeaderBytes are buffered; otherwise the
// message's full size (which may be more than is buffered yet).
std::size_t needed_bytes(std::span<const std::uint8_t> buffered, CommandError& error);

// A parsed message: views into the caller's bytes.
struct MessageView {
  Header header;
  std::span<const std::uint8_t> payload;
  std::span<const std::uint8_t> signing_input;  // header + payload: what the tag authenticates
  std::span<const std::uint8_t> tag;            // empty when unsigned
};

// Parses exactly one whole message (bytes.size() must equal its message_size). Checks the header and the
// payload's layout for its type (upload framing, result text, status/telemetry names); deep checks of the
// plan and model bytes are plan::parse / model::parse. Does not check the tag. Real-time safe.
bool parse_message(std::span<const std::uint8_t> bytes, MessageView& out, CommandError& error);

// Writes header + payload into out (which needs message_size bytes) and zeroes the tag room if signed;
// returns the bytes written (0 if out is too small or the payload is too long). Fill the tag afterwards with
// HMAC-SHA256(key, signing_input(out.first(size))). Real-time safe.
std::size_t write_message(const Header& header, std::span<const std::uint8_t> payload,
                          std::span<std::uint8_t> out);
// The signed part (header + payload) and the tag room of a whole signed message written by write_message.
std::span<const std::uint8_t> signing_input(std::span<const std::uint8_t> message);
std::span<std::uint8_t> tag_of(std::span<std::uint8_t> message);

// ---- upload ----
struct UploadView {
  std::span<const std::uint8_t> plan;  // common/plan bytes
  ModelSource model_source = ModelSource::none;
  std::span<const std::uint8_t> model;  // common/model bytes when inline
  std::uint64_t model_reference = 0;    // model::fingerprint when reference
};
std::size_t upload_size(std::size_t plan_bytes, ModelSource source, std::size_t model_bytes);
// Returns the bytes written, 0 if out is too small or the total exceeds kMaxPayload.
std::size_t write_upload(const UploadView& upload, std::span<std::uint8_t> out);
bool parse_upload(std::span<const std::uint8_t> payload, UploadView& out, CommandError& error);

// ---- result ----
struct ResultView {
  Type request = Type::status;
  ResultCode code = ResultCode::accepted;
  std::string_view reason;  // into the payload
  bool accepted() const { return code == ResultCode::accepted; }
};
// Writes a result payload (reason truncated to kMaxReasonBytes, non-printable bytes replaced by '?').
std::size_t write_result(Type request, ResultCode code, std::string_view reason, std::span<std::uint8_t> out);
bool parse_result(std::span<const std::uint8_t> payload, ResultView& out, CommandError& error);

// ---- status_report ----
// Byte layout (kStatusBytes = 288):
//   0 state u8, 1 phase u8, 2 flags u8 (bit0 has_plan, bit1 palm_valid, bit2 predicted_valid, bit3
//   ball_known), 3 ball_state u8, 4 fault u16, 6 reserved u16 (0), 8 tick u64, 16 plan_step i32, 20
//   plan_steps i32, 24 plan_fingerprint u64, 32 model_fingerprint u64, 40 overruns u64, 48 telemetry_drops
//   u64, 56 can_log_drops u64, 64 measured_palm f64[3], 88 predicted_palm f64[3], 112 ball f64[3], 136
//   state_name char[16], 152 phase_name char[16], 168 fault_name char[24], 192 fault_reason char[96] (names
//   NUL-terminated and NUL-padded, printable ASCII, so a host needs no table of the controller's enums).
// The numbers are lancio::rt::State / Phase / FaultCode (firmware/core mailbox.hpp).
inline constexpr std::size_t kStatusBytes = 288;
struct StatusInfo {
  std::uint8_t state = 0, phase = 0, ball_state = 0;
  std::uint16_t fault = 0;
  bool has_plan = false, palm_valid = false, predicted_valid = false, ball_known = false;
  std::uint64_t tick = 0;
  std::int32_t plan_step = -1, plan_steps = 0;
  std::uint64_t plan_fingerprint = 0, model_fingerprint = 0;
  std::uint64_t overruns = 0, telemetry_drops = 0, can_log_drops = 0;
  std::array<double, 3> measured_palm{}, predicted_palm{}, ball{};
  std::array<char, 16> state_name{};
  std::array<char, 16> phase_name{};
  std::array<char, 24> fault_name{};
  std::array<char, 96> fault_reason{};
};
// Copies text into a fixed name field, truncated, NUL-terminated, non-printable bytes replaced by '?'.
template <std::size_t N>
void set_text(std::array<char, N>& field, std::string_view text) {
  field.fill('\0');
  for (std::size_t i = 0; i < text.size() && i + 1 < N; ++i) {
    const char c = text[i];
    field[i] = (c >= 0x20 && c < 0x7f) ? c : '?';
  }
}
template <std::size_t N>
std::string_view text_of(const std::array<char, N>& field) {
  std::size_t n = 0;
  while (n < N && field[n] != '\0') ++n;
  return {field.data(), n};
}
std::size_t write_status(const StatusInfo& status, std::span<std::uint8_t> out);  // kStatusBytes or 0
bool parse_status(std::span<const std::uint8_t> payload, StatusInfo& out, CommandError& error);

// ---- telemetry ----
// One loop tick as the stream carries it: lancio::rt::TelemetryRecord (firmware/telemetry) on the wire, plus
// the count of records this subscriber lost. Byte layout (version 1: kTelemetryBytesV1 = 248; version 2:
// kTelemetryBytes = 328, the same then 248 correction f64[7], 304 reference f64[3]):
//   0 tick u64, 8 time_ns i64 (loop time since start), 16 plan_step i32 (-1 none), 20 flags u32 (the
//   controller's telemetry_flags: bit0 hand_open_sent, bit1 hand_opened, bit2 palm_valid, bit3
//   predicted_valid, bit4 plan_palm_valid, bit5 ball_known, bit6 overrun, bit7 fault_latched, bit8
//   commands_sent, bit9 reading_dropped: an implausible reading was dropped since the previous record, bit10
//   corrected: the step went out with the online correction, bit11 correction_limited: a limit cut it), 24
//   state u8, 25 phase u8, 26 fault u16, 28 ball_state u8, 29 reserved u8 (0), 30 reserved u16 (0), 32
//   dropped u64 (records this subscriber lost so far: the server never blocks the writer for a slow client),
//   40 commands f64[7], 96 joint_deg f64[7], 152 measured_palm f64[3], 176 predicted_palm f64[3],
//   200 plan_palm f64[3], 224 ball f64[3]; version 2: 248 correction f64[7] (deg/s added to the plan's
//   commands, which `commands` include), 304 reference f64[3] (the palm the correction steered
//   measured_palm to). Unknown values are NaN (correction and reference in version 1: NaN).
inline constexpr std::size_t kTelemetryBytesV1 = 248;
inline constexpr std::size_t kTelemetryBytes = 328;
inline constexpr std::uint8_t kTelemetryVersion = 2;  // the newest stream version
inline constexpr int kTelemetryJoints = robot::kArmJoints;
namespace telemetry_flag {
inline constexpr std::uint32_t hand_open_sent = 1u << 0, hand_opened = 1u << 1, palm_valid = 1u << 2,
                               predicted_valid = 1u << 3, plan_palm_valid = 1u << 4, ball_known = 1u << 5,
                               overrun = 1u << 6, fault_latched = 1u << 7, commands_sent = 1u << 8,
                               reading_dropped = 1u << 9, corrected = 1u << 10, correction_limited = 1u << 11;
}
struct TelemetrySample {
  std::uint64_t tick = 0;
  std::int64_t time_ns = 0;
  std::int32_t plan_step = -1;
  std::uint32_t flags = 0;
  std::uint8_t state = 0, phase = 0, ball_state = 0;
  std::uint16_t fault = 0;
  std::uint64_t dropped = 0;
  std::array<double, kTelemetryJoints> commands{}, joint_deg{};
  std::array<double, 3> measured_palm{}, predicted_palm{}, plan_palm{}, ball{};
  std::array<double, kTelemetryJoints> correction{};
  std::array<double, 3> reference{};
};
// Writes the record in stream version 1 or 2: returns its bytes (kTelemetryBytesV1 / kTelemetryBytes), or 0
// if out is too small or the version unknown.
std::size_t write_telemetry(const TelemetrySample& sample, std::span<std::uint8_t> out,
                            std::uint8_t version = kTelemetryVersion);
// Either version, told by the payload's size.
bool parse_telemetry(std::span<const std::uint8_t> payload, TelemetrySample& out, CommandError& error);
// The stream version a subscribe payload asks for (empty: 1); false (and `error`) if it is not 1 or 2.
bool parse_subscribe(std::span<const std::uint8_t> payload, std::uint8_t& version, CommandError& error);

// ---- counters ----
// What the controller dropped or refused since it started. Byte layout (kCountersBytes = 64), all u64:
//   0 implausible_joint (arm joint positions dropped: a jump the joint cannot make), 8 implausible_palm (PALM
//   positions dropped likewise), 16 unconfirmed_status (STATUS frames the board's next STATUS contradicted),
//   24 foreign_frames (frames of another bus master), 32 resent_commands (mode switches / setup moves sent
//   again), 40 clients_dropped (command-server connections closed for sending nothing in time), 48
//   clients_evicted (idle connections closed to make room), 56 clients_refused (connections refused: full).
inline constexpr std::size_t kCountersBytes = 64;
struct Counters {
  std::uint64_t implausible_joint = 0, implausible_palm = 0, unconfirmed_status = 0, foreign_frames = 0,
                resent_commands = 0, clients_dropped = 0, clients_evicted = 0, clients_refused = 0;
};
std::size_t write_counters(const Counters& counters, std::span<std::uint8_t> out);  // kCountersBytes or 0
bool parse_counters(std::span<const std::uint8_t> payload, Counters& out, CommandError& error);

// ---- key file ----
using Key = std::array<std::uint8_t, kKeyBytes>;
// The contents of a key file: exactly 32 raw bytes, or 64 hex characters (optionally followed by whitespace,
// e.g. a newline). Anything else is an error naming what is wrong ("too short", "not hexadecimal", ...).
bool parse_key(std::span<const std::uint8_t> contents, Key& out, CommandError& error);
// Why a key file's permission bits (st_mode) are not acceptable, or "" if they are: the file must not be
// readable, writable or executable by others (0600 or 0640 are fine).
std::string_view key_mode_problem(std::uint32_t st_mode);
// Reads a key file: a regular file, permissions as key_mode_problem, contents as parse_key. Returns "" and
// fills out, or why the file is not a key ("cannot open: No such file or directory", "too short: ..."); out
// is then untouched. The bytes read are wiped. Start-up only: opens and reads a file.
std::string read_key_file(const std::string& path, Key& out);

// ---- sequence ----
// Last sequence seen for one key: accepts strictly increasing sequences only. Real-time safe.
class SequenceWindow {
 public:
  explicit SequenceWindow(std::uint64_t last_seen = 0) : last_(last_seen) {}
  // true (and remembers it) if sequence > the last accepted one.
  bool accept(std::uint64_t sequence) {
    if (sequence <= last_) return false;
    last_ = sequence;
    return true;
  }
  std::uint64_t last() const { return last_; }

 private:
  std::uint64_t last_;
};

}  // namespace lancio::command
