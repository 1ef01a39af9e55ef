#include "lancio/common/command.hpp"

#include <fcntl.h>
#include <string.h>  // explicit_bzero
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <limits>

#include "lancio/common/little_endian.hpp"

#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"

namespace lancio::command {
namespace {

// Little-endian field access (the format is LE on every host).
using le::get_f64;
using le::get_u16;
using le::get_u32;
using le::get_u64;
using le::put_f64;
using le::put_u16;
using le::put_u32;
using le::put_u64;

bool fail(CommandError& e, std::string_view field, std::string_view reason) {
  e = CommandError{field, reason};
  return false;
}

constexpr std::size_t kOffMagic = 0, kOffVersion = 4, kOffType = 6, kOffFlags = 7, kOffSequence = 8,
                      kOffLength = 16, kOffReserved = 20;
static_assert(kOffReserved + 4 == kHeaderBytes);
static_assert(plan::kMaxBytes + model::kMaxBytes + 13 <= kMaxPayload,
              "an upload of the largest plan and model fits");

bool known_type(std::uint8_t t) {
  switch (static_cast<Type>(t)) {
    case Type::upload:
    case Type::start:
    case Type::abort:
    case Type::status:
    case Type::reset:
    case Type::subscribe:
    case Type::counters:
    case Type::result:
    case Type::status_report:
    case Type::telemetry:
    case Type::counters_report:
      return true;
  }
  return false;
}

constexpr std::size_t kResultFixed = 4;
constexpr std::size_t kUploadMin = 4 + 1;

// Reads a fixed name field: NUL-terminated within the field, printable ASCII before, NUL after.
template <std::size_t N>
bool get_text(const std::uint8_t* p, std::array<char, N>& out, std::string_view field, CommandError& error) {
  std::size_t n = 0;
  while (n < N && p[n] != 0) {
    if (p[n] < 0x20 || p[n] >= 0x7f) return fail(error, field, "is not printable ASCII");
    ++n;
  }
  if (n == N) return fail(error, field, "is not NUL-terminated");
  for (std::size_t i = n; i < N; ++i)
    if (p[i] != 0) return fail(error, field, "has bytes after its NUL");
  std::memcpy(out.data(), p, N);
  return true;
}
template <std::size_t N>
void put_text(std::uint8_t* p, const std::array<char, N>& text) {
  std::size_t n = 0;
  while (n + 1 < N && text[n] != '\0') {
    const char c = text[n];
    p[n] = (c >= 0x20 && c < 0x7f) ? static_cast<std::uint8_t>(c) : static_cast<std::uint8_t>('?');
    ++n;
  }
  std::memset(p + n, 0, N - n);
}

int hex_value(std::uint8_t c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

}  // namespace

std::string_view to_string(Type t) {
  switch (t) {
    case Type::upload:
      return "upload";
    case Type::start:
      return "start";
    case Type::abort:
      return "abort";
    case Type::status:
      return "status";
    case Type::reset:
      return "reset";
    case Type::subscribe:
      return "subscribe";
    case Type::result:
      return "result";
    case Type::status_report:
      return "status_report";
    case Type::telemetry:
      return "telemetry";
    case Type::counters:
      return "counters";
    case Type::counters_report:
      return "counters_report";
  }
  return "unknown";
}

std::string_view to_string(ResultCode c) {
  switch (c) {
    case ResultCode::accepted:
      return "accepted";
    case ResultCode::malformed:
      return "malformed";
    case ResultCode::unauthenticated:
      return "unauthenticated";
    case ResultCode::replayed:
      return "replayed";
    case ResultCode::invalid_plan:
      return "invalid_plan";
    case ResultCode::invalid_model:
      return "invalid_model";
    case ResultCode::refused:
      return "refused";
    case ResultCode::busy:
      return "busy";
    case ResultCode::timeout:
      return "timeout";
    case ResultCode::unsupported:
      return "unsupported";
  }
  return "unknown";
}

std::size_t message_size(const Header& header) {
  return kHeaderBytes + header.payload_length + (header.is_signed() ? kTagBytes : 0);
}

bool parse_header(std::span<const std::uint8_t> bytes, Header& out, CommandError& error) {
  if (bytes.size() < kHeaderBytes) return fail(error, "size", "shorter than the message header (24 bytes)");
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p + kOffMagic, kMagic.data(), kMagic.size()) != 0)
    return fail(error, "magic", "not a lancio command message (expected LNCC)");
  if (get_u16(p + kOffVersion) != kVersion)
    return fail(error, "version", "unsupported message version (expected 1)");
  const std::uint8_t type = p[kOffType];
  if (!known_type(type)) return fail(error, "type", "unknown message type");
  const std::uint8_t flags = p[kOffFlags];
  if ((flags & ~kFlagSigned) != 0) return fail(error, "flags", "unknown flag bits");
  if (get_u32(p + kOffReserved) != 0) return fail(error, "reserved", "must be zero");
  const std::uint32_t length = get_u32(p + kOffLength);
  if (length > kMaxPayload) return fail(error, "payload_length", "exceeds 1 MiB");
  switch (static_cast<Type>(type)) {
    case Type::upload:
      if (length < kUploadMin) return fail(error, "payload_length", "too short for an upload");
      break;
    case Type::start:
    case Type::abort:
    case Type::status:
    case Type::reset:
    case Type::counters:
      if (length != 0) return fail(error, "payload_length", "must be zero for this request");
      break;
    case Type::subscribe:
      if (length > 1)
        return fail(error, "payload_length", "must be 0 or 1 (the telemetry version) for a subscribe");
      break;
    case Type::result:
      if (length < kResultFixed || length > kResultFixed + kMaxReasonBytes)
        return fail(error, "payload_length", "out of range for a result");
      break;
    case Type::status_report:
      if (length != kStatusBytes) return fail(error, "payload_length", "must be 288 for a status report");
      break;
    case Type::telemetry:
      if (length != kTelemetryBytesV1 && length != kTelemetryBytes)
        return fail(error, "payload_length", "must be 248 or 328 for a telemetry record");
      break;
    case Type::counters_report:
      if (length != kCountersBytes) return fail(error, "payload_length", "must be 64 for a counters report");
      break;
  }
  out.type = static_cast<Type>(type);
  out.flags = flags;
  out.sequence = get_u64(p + kOffSequence);
  out.payload_length = length;
  return true;
}

std::size_t needed_bytes(std::span<const std::uint8_t> buffered, CommandError& error) {
  if (buffered.size() < kHeaderBytes) {
    // Fail early on a wrong magic so a client speaking something else gets an answer at once.
    for (std::size_t i = 0; i < buffered.size() && i < kMagic.size(); ++i)
      if (buffered[i] != static_cast<std::uint8_t>(kMagic[i])) {
        fail(error, "magic", "not a lancio command message (expected LNCC)");
        return 0;
      }
    return kHeaderBytes;
  }
  Header h;
  if (!parse_header(buffered, h, error)) return 0;
  return message_size(h);
}

bool parse_message(std::span<const std::uint8_t> bytes, MessageView& out, CommandError& error) {
  Header h;
  if (!parse_header(bytes, h, error)) return false;
  if (bytes.size() != message_size(h))
    return fail(error, "size",
                bytes.size() < message_size(h) ? "shorter than its payload_length says"
                                               : "longer than its payload_length says");
  const auto payload = bytes.subspan(kHeaderBytes, h.payload_length);
  // Check the payload's own layout so that a parsed message is always usable.
  switch (h.type) {
    case Type::upload: {
      UploadView u;
      if (!parse_upload(payload, u, error)) return false;
      break;
    }
    case Type::result: {
      ResultView r;
      if (!parse_result(payload, r, error)) return false;
      break;
    }
    case Type::status_report: {
      StatusInfo s;
      if (!parse_status(payload, s, error)) return false;
      break;
    }
    case Type::telemetry: {
      TelemetrySample t;
      if (!parse_telemetry(payload, t, error)) return false;
      break;
    }
    case Type::subscribe: {
      std::uint8_t version = 0;
      if (!parse_subscribe(payload, version, error)) return false;
      break;
    }
    case Type::counters_report: {
      Counters c;
      if (!parse_counters(payload, c, error)) return false;
      break;
    }
    default:
      break;
  }
  out.header = h;
  out.payload = payload;
  out.signing_input = bytes.first(kHeaderBytes + h.payload_length);
  out.tag = h.is_signed() ? bytes.subspan(kHeaderBytes + h.payload_length, kTagBytes)
                          : std::span<const std::uint8_t>{};
  return true;
}

std::size_t write_message(const Header& header, std::span<const std::uint8_t> payload,
                          std::span<std::uint8_t> out) {
  if (payload.size() > kMaxPayload || payload.size() != header.payload_length) return 0;
  const std::size_t size = message_size(header);
  if (out.size() < size) return 0;
  std::uint8_t* p = out.data();
  std::memcpy(p + kOffMagic, kMagic.data(), kMagic.size());
  put_u16(p + kOffVersion, kVersion);
  p[kOffType] = static_cast<std::uint8_t>(header.type);
  p[kOffFlags] = header.flags;
  put_u64(p + kOffSequence, header.sequence);
  put_u32(p + kOffLength, header.payload_length);
  put_u32(p + kOffReserved, 0);
  if (!payload.empty()) std::memcpy(p + kHeaderBytes, payload.data(), payload.size());
  if (header.is_signed()) std::memset(p + kHeaderBytes + payload.size(), 0, kTagBytes);
  return size;
}

std::span<const std::uint8_t> signing_input(std::span<const std::uint8_t> message) {
  if (message.size() < kHeaderBytes + kTagBytes) return {};
  return message.first(message.size() - kTagBytes);
}

std::span<std::uint8_t> tag_of(std::span<std::uint8_t> message) {
  if (message.size() < kHeaderBytes + kTagBytes) return {};
  return message.last(kTagBytes);
}

// ---- upload ----
std::size_t upload_size(std::size_t plan_bytes, ModelSource source, std::size_t model_bytes) {
  std::size_t n = 4 + plan_bytes + 1;
  if (source == ModelSource::inline_bytes) n += model_bytes;
  if (source == ModelSource::reference) n += 8;
  return n;
}

std::size_t write_upload(const UploadView& upload, std::span<std::uint8_t> out) {
  const std::size_t size = upload_size(upload.plan.size(), upload.model_source, upload.model.size());
  if (size > kMaxPayload || out.size() < size) return 0;
  std::uint8_t* p = out.data();
  put_u32(p, static_cast<std::uint32_t>(upload.plan.size()));
  if (!upload.plan.empty()) std::memcpy(p + 4, upload.plan.data(), upload.plan.size());
  std::uint8_t* q = p + 4 + upload.plan.size();
  *q++ = static_cast<std::uint8_t>(upload.model_source);
  if (upload.model_source == ModelSource::inline_bytes && !upload.model.empty())
    std::memcpy(q, upload.model.data(), upload.model.size());
  if (upload.model_source == ModelSource::reference) put_u64(q, upload.model_reference);
  return size;
}

bool parse_upload(std::span<const std::uint8_t> payload, UploadView& out, CommandError& error) {
  if (payload.size() < kUploadMin) return fail(error, "payload_length", "too short for an upload");
  if (payload.size() > kMaxPayload) return fail(error, "payload_length", "exceeds 1 MiB");
  const std::uint32_t plan_length = get_u32(payload.data());
  if (plan_length == 0) return fail(error, "plan_length", "is zero");
  if (plan_length > plan::kMaxBytes) return fail(error, "plan_length", "larger than the largest plan");
  if (plan_length > payload.size() - kUploadMin) return fail(error, "plan_length", "runs past the payload");
  const auto plan = payload.subspan(4, plan_length);
  const std::uint8_t source = payload[4 + plan_length];
  const auto rest = payload.subspan(4 + plan_length + 1);
  UploadView u;
  u.plan = plan;
  switch (static_cast<ModelSource>(source)) {
    case ModelSource::none:
      if (!rest.empty()) return fail(error, "model", "bytes after model_source none");
      break;
    case ModelSource::inline_bytes:
      if (rest.empty()) return fail(error, "model", "inline model is empty");
      if (rest.size() > model::kMaxBytes) return fail(error, "model", "larger than the largest model");
      u.model = rest;
      break;
    case ModelSource::reference:
      if (rest.size() != 8) return fail(error, "model", "a model reference is 8 bytes");
      u.model_reference = get_u64(rest.data());
      if (u.model_reference == 0) return fail(error, "model", "reference fingerprint is zero");
      break;
    default:
      return fail(error, "model_source", "must be none (0), inline (1) or reference (2)");
  }
  u.model_source = static_cast<ModelSource>(source);
  out = u;
  return true;
}

// ---- result ----
std::size_t write_result(Type request, ResultCode code, std::string_view reason,
                         std::span<std::uint8_t> out) {
  const std::size_t n = reason.size() < kMaxReasonBytes ? reason.size() : kMaxReasonBytes;
  if (out.size() < kResultFixed + n) return 0;
  std::uint8_t* p = out.data();
  p[0] = static_cast<std::uint8_t>(request);
  p[1] = static_cast<std::uint8_t>(code);
  put_u16(p + 2, static_cast<std::uint16_t>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const char c = reason[i];
    p[kResultFixed + i] =
        (c >= 0x20 && c < 0x7f) ? static_cast<std::uint8_t>(c) : static_cast<std::uint8_t>('?');
  }
  return kResultFixed + n;
}

bool parse_result(std::span<const std::uint8_t> payload, ResultView& out, CommandError& error) {
  if (payload.size() < kResultFixed) return fail(error, "payload_length", "too short for a result");
  const std::uint8_t* p = payload.data();
  if (!known_type(p[0]) || !is_request(static_cast<Type>(p[0])))
    return fail(error, "request", "is not a request type");
  if (p[1] > static_cast<std::uint8_t>(ResultCode::unsupported))
    return fail(error, "code", "unknown result code");
  const std::uint16_t n = get_u16(p + 2);
  if (n > kMaxReasonBytes) return fail(error, "reason_length", "exceeds 256");
  if (kResultFixed + n != payload.size())
    return fail(error, "reason_length", "does not match the payload length");
  for (std::size_t i = 0; i < n; ++i)
    if (p[kResultFixed + i] < 0x20 || p[kResultFixed + i] >= 0x7f)
      return fail(error, "reason", "is not printable ASCII");
  if (p[1] != static_cast<std::uint8_t>(ResultCode::accepted) && n == 0)
    return fail(error, "reason", "a refusal must say why");
  out.request = static_cast<Type>(p[0]);
  out.code = static_cast<ResultCode>(p[1]);
  out.reason = std::string_view(reinterpret_cast<const char*>(p + kResultFixed), n);
  return true;
}

// ---- status ----
std::size_t write_status(const StatusInfo& s, std::span<std::uint8_t> out) {
  if (out.size() < kStatusBytes) return 0;
  std::uint8_t* p = out.data();
  p[0] = s.state;
  p[1] = s.phase;
  p[2] = static_cast<std::uint8_t>((s.has_plan ? 1 : 0) | (s.palm_valid ? 2 : 0) |
                                   (s.predicted_valid ? 4 : 0) | (s.ball_known ? 8 : 0));
  p[3] = s.ball_state;
  put_u16(p + 4, s.fault);
  put_u16(p + 6, 0);
  put_u64(p + 8, s.tick);
  put_u32(p + 16, static_cast<std::uint32_t>(s.plan_step));
  put_u32(p + 20, static_cast<std::uint32_t>(s.plan_steps));
  put_u64(p + 24, s.plan_fingerprint);
  put_u64(p + 32, s.model_fingerprint);
  put_u64(p + 40, s.overruns);
  put_u64(p + 48, s.telemetry_drops);
  put_u64(p + 56, s.can_log_drops);
  for (int a = 0; a < 3; ++a) {
    put_f64(p + 64 + 8 * a, s.measured_palm[a]);
    put_f64(p + 88 + 8 * a, s.predicted_palm[a]);
    put_f64(p + 112 + 8 * a, s.ball[a]);
  }
  put_text(p + 136, s.state_name);
  put_text(p + 152, s.phase_name);
  put_text(p + 168, s.fault_name);
  put_text(p + 192, s.fault_reason);
  return kStatusBytes;
}

bool parse_status(std::span<const std::uint8_t> payload, StatusInfo& out, CommandError& error) {
  if (payload.size() != kStatusBytes) return fail(error, "payload_length", "must be 288 for a status report");
  const std::uint8_t* p = payload.data();
  if ((p[2] & ~0x0Fu) != 0) return fail(error, "status.flags", "unknown flag bits");
  if (get_u16(p + 6) != 0) return fail(error, "status.reserved", "must be zero");
  StatusInfo s;
  if (!get_text(p + 136, s.state_name, "status.state_name", error)) return false;
  if (!get_text(p + 152, s.phase_name, "status.phase_name", error)) return false;
  if (!get_text(p + 168, s.fault_name, "status.fault_name", error)) return false;
  if (!get_text(p + 192, s.fault_reason, "status.fault_reason", error)) return false;
  s.state = p[0];
  s.phase = p[1];
  s.has_plan = (p[2] & 1) != 0;
  s.palm_valid = (p[2] & 2) != 0;
  s.predicted_valid = (p[2] & 4) != 0;
  s.ball_known = (p[2] & 8) != 0;
  s.ball_state = p[3];
  s.fault = get_u16(p + 4);
  s.tick = get_u64(p + 8);
  s.plan_step = static_cast<std::int32_t>(get_u32(p + 16));
  s.plan_steps = static_cast<std::int32_t>(get_u32(p + 20));
  s.plan_fingerprint = get_u64(p + 24);
  s.model_fingerprint = get_u64(p + 32);
  s.overruns = get_u64(p + 40);
  s.telemetry_drops = get_u64(p + 48);
  s.can_log_drops = get_u64(p + 56);
  for (int a = 0; a < 3; ++a) {
    s.measured_palm[a] = get_f64(p + 64 + 8 * a);
    s.predicted_palm[a] = get_f64(p + 88 + 8 * a);
    s.ball[a] = get_f64(p + 112 + 8 * a);
  }
  out = s;
  return true;
}

// ---- counters ----
std::size_t write_counters(const Counters& c, std::span<std::uint8_t> out) {
  if (out.size() < kCountersBytes) return 0;
  std::uint8_t* p = out.data();
  const std::uint64_t v[8] = {c.implausible_joint, c.implausible_palm, c.unconfirmed_status,
                              c.foreign_frames,    c.resent_commands,  c.clients_dropped,
                              c.clients_evicted,   c.clients_refused};
  for (int i = 0; i < 8; ++i) put_u64(p + 8 * i, v[i]);
  return kCountersBytes;
}

bool parse_counters(std::span<const std::uint8_t> payload, Counters& out, CommandError& error) {
  if (payload.size() != kCountersBytes)
    return fail(error, "payload_length", "must be 64 for a counters report");
  const std::uint8_t* p = payload.data();
  Counters c;
  std::uint64_t* v[8] = {&c.implausible_joint, &c.implausible_palm, &c.unconfirmed_status,
                         &c.foreign_frames,    &c.resent_commands,  &c.clients_dropped,
                         &c.clients_evicted,   &c.clients_refused};
  for (int i = 0; i < 8; ++i) *v[i] = get_u64(p + 8 * i);
  out = c;
  return true;
}

// ---- telemetry ----
std::size_t write_telemetry(const TelemetrySample& t, std::span<std::uint8_t> out, std::uint8_t version) {
  if (version != 1 && version != 2) return 0;
  const std::size_t size = version == 1 ? kTelemetryBytesV1 : kTelemetryBytes;
  if (out.size() < size) return 0;
  std::uint8_t* p = out.data();
  put_u64(p + 0, t.tick);
  put_u64(p + 8, static_cast<std::uint64_t>(t.time_ns));
  put_u32(p + 16, static_cast<std::uint32_t>(t.plan_step));
  put_u32(p + 20, t.flags);
  p[24] = t.state;
  p[25] = t.phase;
  put_u16(p + 26, t.fault);
  p[28] = t.ball_state;
  p[29] = 0;
  put_u16(p + 30, 0);
  put_u64(p + 32, t.dropped);
  for (int j = 0; j < kTelemetryJoints; ++j) {
    put_f64(p + 40 + 8 * j, t.commands[j]);
    put_f64(p + 96 + 8 * j, t.joint_deg[j]);
  }
  for (int a = 0; a < 3; ++a) {
    put_f64(p + 152 + 8 * a, t.measured_palm[a]);
    put_f64(p + 176 + 8 * a, t.predicted_palm[a]);
    put_f64(p + 200 + 8 * a, t.plan_palm[a]);
    put_f64(p + 224 + 8 * a, t.ball[a]);
  }
  if (version >= 2) {
    for (int j = 0; j < kTelemetryJoints; ++j) put_f64(p + 248 + 8 * j, t.correction[j]);
    for (int a = 0; a < 3; ++a) put_f64(p + 304 + 8 * a, t.reference[a]);
  }
  return size;
}

bool parse_telemetry(std::span<const std::uint8_t> payload, TelemetrySample& out, CommandError& error) {
  if (payload.size() != kTelemetryBytesV1 && payload.size() != kTelemetryBytes)
    return fail(error, "payload_length", "must be 248 or 328 for a telemetry record");
  const std::uint8_t* p = payload.data();
  if (p[29] != 0 || get_u16(p + 30) != 0) return fail(error, "telemetry.reserved", "must be zero");
  TelemetrySample t;
  t.tick = get_u64(p + 0);
  t.time_ns = static_cast<std::int64_t>(get_u64(p + 8));
  t.plan_step = static_cast<std::int32_t>(get_u32(p + 16));
  t.flags = get_u32(p + 20);
  t.state = p[24];
  t.phase = p[25];
  t.fault = get_u16(p + 26);
  t.ball_state = p[28];
  t.dropped = get_u64(p + 32);
  for (int j = 0; j < kTelemetryJoints; ++j) {
    t.commands[j] = get_f64(p + 40 + 8 * j);
    t.joint_deg[j] = get_f64(p + 96 + 8 * j);
  }
  for (int a = 0; a < 3; ++a) {
    t.measured_palm[a] = get_f64(p + 152 + 8 * a);
    t.predicted_palm[a] = get_f64(p + 176 + 8 * a);
    t.plan_palm[a] = get_f64(p + 200 + 8 * a);
    t.ball[a] = get_f64(p + 224 + 8 * a);
  }
  const bool v2 = payload.size() == kTelemetryBytes;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  for (int j = 0; j < kTelemetryJoints; ++j) t.correction[j] = v2 ? get_f64(p + 248 + 8 * j) : kNaN;
  for (int a = 0; a < 3; ++a) t.reference[a] = v2 ? get_f64(p + 304 + 8 * a) : kNaN;
  out = t;
  return true;
}

bool parse_subscribe(std::span<const std::uint8_t> payload, std::uint8_t& version, CommandError& error) {
  if (payload.size() > 1)
    return fail(error, "payload_length", "must be 0 or 1 (the telemetry version) for a subscribe");
  const std::uint8_t v = payload.empty() ? 1 : payload[0];
  if (v != 1 && v != 2) return fail(error, "subscribe.version", "must be 1 or 2");
  version = v;
  return true;
}

// ---- key file ----
bool parse_key(std::span<const std::uint8_t> contents, Key& out, CommandError& error) {
  if (contents.size() == kKeyBytes) {
    std::memcpy(out.data(), contents.data(), kKeyBytes);
    return true;
  }
  std::size_t n = contents.size();
  while (n > 0 && (contents[n - 1] == '\n' || contents[n - 1] == '\r' || contents[n - 1] == ' ' ||
                   contents[n - 1] == '\t'))
    --n;
  if (n < 2 * kKeyBytes) {
    if (contents.size() < kKeyBytes)
      return fail(error, "key", "too short: expected 32 raw bytes or 64 hexadecimal characters");
    return fail(error, "key", "neither 32 raw bytes nor 64 hexadecimal characters (too short for hex)");
  }
  if (n > 2 * kKeyBytes)
    return fail(error, "key", "too long: expected 32 raw bytes or 64 hexadecimal characters");
  Key k{};
  for (std::size_t i = 0; i < kKeyBytes; ++i) {
    const int hi = hex_value(contents[2 * i]), lo = hex_value(contents[2 * i + 1]);
    if (hi < 0 || lo < 0) return fail(error, "key", "64 characters but not hexadecimal");
    k[i] = static_cast<std::uint8_t>(hi << 4 | lo);
  }
  out = k;
  return true;
}

std::string_view key_mode_problem(std::uint32_t st_mode) {
  if ((st_mode & 0007u) != 0) return "is accessible by other users (chmod 600, or 640 for a group)";
  return {};
}

std::string read_key_file(const std::string& path, Key& out) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return std::string("cannot open: ") + std::strerror(errno);
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return "is not a regular file";
  }
  if (const auto problem = key_mode_problem(static_cast<std::uint32_t>(st.st_mode)); !problem.empty()) {
    ::close(fd);
    return std::string(problem);
  }
  std::uint8_t buf[256];
  std::size_t n = 0;
  int read_errno = 0;
  while (n < sizeof buf) {
    const ssize_t r = ::read(fd, buf + n, sizeof buf - n);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) read_errno = errno;
    if (r <= 0) break;
    n += static_cast<std::size_t>(r);
  }
  ::close(fd);
  Key key{};
  CommandError error;
  const bool ok = read_errno == 0 && parse_key(std::span<const std::uint8_t>(buf, n), key, error);
  explicit_bzero(buf, sizeof buf);
  if (read_errno != 0) return std::string("cannot read: ") + std::strerror(read_errno);
  if (!ok) return std::string(error.reason);
  out = key;
  explicit_bzero(key.data(), key.size());
  return {};
}

}  // namespace lancio::command
