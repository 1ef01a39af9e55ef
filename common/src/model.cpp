#include "lancio/common/model.hpp"

#include <cmath>
#include <cstring>

#include "lancio/common/little_endian.hpp"

#include "lancio/common/crc32.hpp"

namespace lancio::model {
namespace {

// Little-endian field access on byte spans (the format is LE on every host).
using le::get_f64;
using le::get_u16;
using le::get_u32;
using le::get_u64;
using le::put_f64;
using le::put_u16;
using le::put_u32;
using le::put_u64;

// Header layout (byte offsets).
constexpr std::size_t kOffMagic = 0, kOffVersion = 4, kOffKind = 6, kOffFlags = 7, kOffInputs = 8,
                      kOffOutputs = 10, kOffHidden = 12, kOffOutputDelays = 14, kOffInputDelays = 16,
                      kOffReserved16 = 18, kOffDt = 20, kOffWeightCount = 24;
static_assert(kOffWeightCount + 4 == kHeaderBytes);
constexpr std::size_t kOffNorm = kHeaderBytes;
constexpr std::size_t kAttachmentFrameBytes = 12;                       // magic, length, CRC
static_assert(kMaxWeights == lstm_layout(kMaxLstmHidden, true).count);  // 4*128*(14+128+1) + 3*128 + 3

bool fail(ModelError& e, std::string_view field, std::string_view reason, int index = -1) {
  e = ModelError{field, reason, index};
  return false;
}

std::size_t count_for(std::uint8_t kind, int hidden, int output_delays, int input_delays, bool integral) {
  if (kind == static_cast<std::uint8_t>(Kind::narx))
    return narx_layout(hidden, output_delays, input_delays, integral).count;
  if (kind == static_cast<std::uint8_t>(Kind::lstm)) return lstm_layout(hidden, integral).count;
  return 0;
}

bool check_dimensions(std::uint8_t kind, int hidden, int output_delays, int input_delays, bool integral,
                      ModelError& error) {
  if (kind == static_cast<std::uint8_t>(Kind::narx)) {
    if (hidden < 1) return fail(error, "hidden", "is zero");
    if (hidden > kMaxNarxHidden) return fail(error, "hidden", "exceeds 64 for a NARX");
    if (output_delays > kMaxDelays || (output_delays < 1 && !integral))
      return fail(error, "output_delays", "must be in 1..8 for a NARX (0 only with the command integral)");
    if (input_delays < 1 || input_delays > kMaxDelays)
      return fail(error, "input_delays", "must be in 1..8 for a NARX");
    return true;
  }
  if (kind == static_cast<std::uint8_t>(Kind::lstm)) {
    if (hidden < 1) return fail(error, "hidden", "is zero");
    if (hidden > kMaxLstmHidden) return fail(error, "hidden", "exceeds 128 for an LSTM");
    if (output_delays != 0) return fail(error, "output_delays", "must be 0 for an LSTM");
    if (input_delays != 0) return fail(error, "input_delays", "must be 0 for an LSTM");
    return true;
  }
  return fail(error, "kind", "must be narx (1) or lstm (2)");
}

bool check_dt(std::uint32_t dt_us, ModelError& error) {
  if (dt_us == 0 || dt_us > 1000000) return fail(error, "dt_us", "must be in 1..1000000 us");
  return true;
}

// Normalisation values in file order: input offset, input scale, output offset, output scale, and with the
// command integral, integral offset, integral scale.
int norm_values(bool integral) {
  return 2 * (kInputs + kOutputs) + (integral ? 2 * kInputs : 0);
}
std::size_t norm_bytes(bool integral) {
  return kNormBytes + (integral ? kIntegralNormBytes : 0);
}

template <typename Get>
bool check_normalisation(Get get, bool integral, ModelError& error) {
  int n = 0;
  for (int i = 0; i < kInputs; ++i, ++n)
    if (!std::isfinite(get(n))) return fail(error, "input_offset", "is not a finite number", i);
  for (int i = 0; i < kInputs; ++i, ++n)
    if (!(std::isfinite(get(n)) && get(n) > 0.0))
      return fail(error, "input_scale", "must be finite and > 0", i);
  for (int i = 0; i < kOutputs; ++i, ++n)
    if (!std::isfinite(get(n))) return fail(error, "output_offset", "is not a finite number", i);
  for (int i = 0; i < kOutputs; ++i, ++n)
    if (!(std::isfinite(get(n)) && get(n) > 0.0))
      return fail(error, "output_scale", "must be finite and > 0", i);
  if (!integral) return true;
  for (int i = 0; i < kInputs; ++i, ++n)
    if (!std::isfinite(get(n))) return fail(error, "integral_offset", "is not a finite number", i);
  for (int i = 0; i < kInputs; ++i, ++n)
    if (!(std::isfinite(get(n)) && get(n) > 0.0))
      return fail(error, "integral_scale", "must be finite and > 0", i);
  return true;
}

double norm_value(const Model& m, int n) {
  if (n < kInputs) return m.input_norm.offset[n];
  n -= kInputs;
  if (n < kInputs) return m.input_norm.scale[n];
  n -= kInputs;
  if (n < kOutputs) return m.output_norm.offset[n];
  n -= kOutputs;
  if (n < kOutputs) return m.output_norm.scale[n];
  n -= kOutputs;
  if (n < kInputs) return m.integral_norm.offset[n];
  return m.integral_norm.scale[n - kInputs];
}

std::size_t network_bytes(bool integral, std::size_t weights) {
  return kHeaderBytes + norm_bytes(integral) + weights * 8 + 4;
}

// Writes the serialized network part into a sink (`put(bytes, n)`), in order; returns the bytes written. The
// model has passed check(). One writer for serialize() and fingerprint(), so the two cannot disagree.
// `version` is 1 or 2: the fingerprint always hashes the version the model needs without an attachment.
template <typename Sink>
std::size_t write_network(const Model& m, std::uint16_t version, Sink& sink) {
  std::uint8_t h[kHeaderBytes] = {};
  std::memcpy(h + kOffMagic, kMagic.data(), kMagic.size());
  put_u16(h + kOffVersion, version);
  h[kOffKind] = static_cast<std::uint8_t>(m.kind);
  h[kOffFlags] = m.command_integral ? kFlagCommandIntegral : 0;
  put_u16(h + kOffInputs, kInputs);
  put_u16(h + kOffOutputs, kOutputs);
  put_u16(h + kOffHidden, m.hidden);
  put_u16(h + kOffOutputDelays, m.output_delays);
  put_u16(h + kOffInputDelays, m.input_delays);
  put_u16(h + kOffReserved16, 0);
  put_u32(h + kOffDt, m.dt_us);
  const std::size_t count = m.weight_count();
  put_u32(h + kOffWeightCount, static_cast<std::uint32_t>(count));
  sink.put(h, kHeaderBytes);
  std::uint8_t v[8];
  for (int n = 0; n < norm_values(m.command_integral); ++n) {
    put_f64(v, norm_value(m, n));
    sink.put(v, 8);
  }
  for (std::size_t i = 0; i < count; ++i) {
    put_f64(v, m.weights[i]);
    sink.put(v, 8);
  }
  std::uint8_t c[4];
  put_u32(c, sink.crc);
  sink.put(c, 4);
  return network_bytes(m.command_integral, count);
}

// Sinks keep the running CRC of what they were given (the trailer is the CRC of everything before it).
struct SpanSink {
  std::uint8_t* p;
  std::uint32_t crc = 0;
  void put(const std::uint8_t* bytes, std::size_t n) {
    crc = lancio::crc32(std::span<const std::uint8_t>(bytes, n), crc);
    std::memcpy(p, bytes, n);
    p += n;
  }
};

constexpr std::uint64_t kFnvOffset = 0xcbf29ce484222325ull, kFnvPrime = 0x100000001b3ull;
std::uint64_t fnv1a(std::uint64_t h, const std::uint8_t* bytes, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) h = (h ^ bytes[i]) * kFnvPrime;
  return h;
}

struct HashSink {
  std::uint64_t hash = kFnvOffset;
  std::uint32_t crc = 0;
  void put(const std::uint8_t* bytes, std::size_t n) {
    crc = lancio::crc32(std::span<const std::uint8_t>(bytes, n), crc);
    hash = fnv1a(hash, bytes, n);
  }
};

std::uint16_t network_version(const Model& m) {
  return m.command_integral ? 2 : 1;
}

}  // namespace

std::size_t Model::weight_count() const {
  return count_for(static_cast<std::uint8_t>(kind), hidden, output_delays, input_delays, command_integral);
}

bool check(const Model& m, ModelError& error) {
  if (!check_dimensions(static_cast<std::uint8_t>(m.kind), m.hidden, m.output_delays, m.input_delays,
                        m.command_integral, error))
    return false;
  if (!check_dt(m.dt_us, error)) return false;
  if (!check_normalisation([&](int n) { return norm_value(m, n); }, m.command_integral, error)) return false;
  const std::size_t count = m.weight_count();
  for (std::size_t i = 0; i < count; ++i)
    if (!std::isfinite(m.weights[i]))
      return fail(error, "weights", "is not a finite number", static_cast<int>(i));
  return true;
}

std::size_t serialized_size(const Model& m, std::span<const std::uint8_t> attachment) {
  ModelError ignored;
  if (!check_dimensions(static_cast<std::uint8_t>(m.kind), m.hidden, m.output_delays, m.input_delays,
                        m.command_integral, ignored))
    return 0;
  if (attachment.size() > kMaxAttachmentBytes) return 0;
  return network_bytes(m.command_integral, m.weight_count()) +
         (attachment.empty() ? 0 : kAttachmentFrameBytes + attachment.size());
}

std::size_t serialize(const Model& m, std::span<std::uint8_t> out, std::span<const std::uint8_t> attachment) {
  ModelError ignored;
  if (!check(m, ignored)) return 0;
  const std::size_t size = serialized_size(m, attachment);
  if (size == 0 || out.size() < size) return 0;
  SpanSink sink{out.data()};
  const std::uint16_t version = attachment.empty() ? network_version(m) : 2;
  std::size_t n = write_network(m, version, sink);
  if (attachment.empty()) return n;
  SpanSink frame{out.data() + n};
  frame.put(reinterpret_cast<const std::uint8_t*>(kAttachmentMagic.data()), kAttachmentMagic.size());
  frame.crc = 0;  // the attachment's CRC covers its length and bytes
  std::uint8_t v[4];
  put_u32(v, static_cast<std::uint32_t>(attachment.size()));
  frame.put(v, 4);
  frame.put(attachment.data(), attachment.size());
  put_u32(v, frame.crc);
  frame.put(v, 4);
  return size;
}

bool parse(std::span<const std::uint8_t> bytes, Model& out, ModelError& error,
           std::span<const std::uint8_t>* attachment) {
  // Pass 1: check everything without touching `out`.
  if (bytes.size() < kOffNorm + kNormBytes + 4) return fail(error, "size", "shorter than the model header");
  if (bytes.size() > kMaxBytes)
    return fail(error, "size", "larger than the largest model (LSTM-128 + attachment)");
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p + kOffMagic, kMagic.data(), kMagic.size()) != 0)
    return fail(error, "magic", "not a lancio model (expected LNCM)");
  const std::uint16_t version = get_u16(p + kOffVersion);
  if (version != 1 && version != 2)
    return fail(error, "version", "unsupported model version (this lancio reads 1 and 2)");
  const std::uint8_t kind = p[kOffKind];
  if (kind != static_cast<std::uint8_t>(Kind::narx) && kind != static_cast<std::uint8_t>(Kind::lstm))
    return fail(error, "kind", "must be narx (1) or lstm (2)");
  const std::uint8_t flags = p[kOffFlags];
  if (version == 1 && flags != 0) return fail(error, "flags", "must be zero in a version 1 model");
  if ((flags & ~kFlagCommandIntegral) != 0) return fail(error, "flags", "unknown flag bits");
  const bool integral = (flags & kFlagCommandIntegral) != 0;
  if (get_u16(p + kOffReserved16) != 0) return fail(error, "reserved", "must be zero");
  if (get_u16(p + kOffInputs) != kInputs) return fail(error, "inputs", "must be 7 (the arm's joints)");
  if (get_u16(p + kOffOutputs) != kOutputs) return fail(error, "outputs", "must be 3 (the palm's xyz)");
  const std::uint16_t hidden = get_u16(p + kOffHidden);
  const std::uint16_t output_delays = get_u16(p + kOffOutputDelays);
  const std::uint16_t input_delays = get_u16(p + kOffInputDelays);
  if (!check_dimensions(kind, hidden, output_delays, input_delays, integral, error)) return false;
  const std::size_t count = count_for(kind, hidden, output_delays, input_delays, integral);
  if (get_u32(p + kOffWeightCount) != count)
    return fail(error, "weight_count", "does not match the dimensions");
  const std::size_t net = network_bytes(integral, count);
  if (bytes.size() < net) return fail(error, "size", "does not match the dimensions");
  if (bytes.size() > net && version == 1) return fail(error, "size", "does not match the dimensions");
  const std::size_t body = net - 4;
  if (crc32(bytes.first(body)) != get_u32(p + body)) return fail(error, "crc", "does not match the contents");
  std::span<const std::uint8_t> att;
  if (bytes.size() > net) {
    const std::span<const std::uint8_t> rest = bytes.subspan(net);
    if (rest.size() < kAttachmentFrameBytes) return fail(error, "attachment", "truncated");
    if (std::memcmp(rest.data(), kAttachmentMagic.data(), kAttachmentMagic.size()) != 0)
      return fail(error, "attachment", "bytes after the model are not an attachment (expected LNCX)");
    const std::uint32_t len = get_u32(rest.data() + 4);
    if (len > kMaxAttachmentBytes) return fail(error, "attachment", "larger than 64 KiB");
    if (rest.size() != kAttachmentFrameBytes + len)
      return fail(error, "attachment", "length does not match the file");
    if (crc32(rest.subspan(4, 4 + len)) != get_u32(rest.data() + 8 + len))
      return fail(error, "attachment", "CRC does not match the contents");
    att = rest.subspan(8, len);
  }
  const std::uint32_t dt_us = get_u32(p + kOffDt);
  if (!check_dt(dt_us, error)) return false;
  if (!check_normalisation([&](int n) { return get_f64(p + kOffNorm + 8 * static_cast<std::size_t>(n)); },
                           integral, error))
    return false;
  const std::size_t off_weights = kOffNorm + norm_bytes(integral);
  for (std::size_t i = 0; i < count; ++i)
    if (!std::isfinite(get_f64(p + off_weights + 8 * i)))
      return fail(error, "weights", "is not a finite number", static_cast<int>(i));

  // Pass 2: decode.
  out.kind = static_cast<Kind>(kind);
  out.hidden = hidden;
  out.output_delays = output_delays;
  out.input_delays = input_delays;
  out.command_integral = integral;
  out.dt_us = dt_us;
  const std::uint8_t* q = p + kOffNorm;
  for (int i = 0; i < kInputs; ++i, q += 8) out.input_norm.offset[i] = get_f64(q);
  for (int i = 0; i < kInputs; ++i, q += 8) out.input_norm.scale[i] = get_f64(q);
  for (int i = 0; i < kOutputs; ++i, q += 8) out.output_norm.offset[i] = get_f64(q);
  for (int i = 0; i < kOutputs; ++i, q += 8) out.output_norm.scale[i] = get_f64(q);
  out.integral_norm = Normalisation<kInputs>{};
  if (integral) {
    for (int i = 0; i < kInputs; ++i, q += 8) out.integral_norm.offset[i] = get_f64(q);
    for (int i = 0; i < kInputs; ++i, q += 8) out.integral_norm.scale[i] = get_f64(q);
  }
  for (std::size_t i = 0; i < count; ++i, q += 8) out.weights[i] = get_f64(q);
  if (attachment) *attachment = att;
  return true;
}

std::uint64_t fingerprint(const Model& m) {
  ModelError ignored;
  if (!check(m, ignored)) return 0;
  HashSink sink;
  write_network(m, network_version(m), sink);
  return sink.hash == 0 ? 1 : sink.hash;
}

std::uint64_t fingerprint(std::span<const std::uint8_t> serialized) {
  const std::uint64_t h = fnv1a(kFnvOffset, serialized.data(), serialized.size());
  return h == 0 ? 1 : h;
}

}  // namespace lancio::model
