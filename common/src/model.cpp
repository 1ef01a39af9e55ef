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
constexpr std::size_t kOffMagic = 0, kOffVersion = 4, kOffKind = 6, kOffReserved8 = 7, kOffInputs = 8,
                      kOffOutputs = 10, kOffHidden = 12, kOffOutputDelays = 14, kOffInputDelays = 16,
                      kOffReserved16 = 18, kOffDt = 20, kOffWeightCount = 24;
static_assert(kOffWeightCount + 4 == kHeaderBytes);
constexpr std::size_t kOffNorm = kHeaderBytes;
constexpr std::size_t kOffWeights = kHeaderBytes + kNormBytes;
static_assert(kMaxWeights == lstm_layout(kMaxLstmHidden).count);  // 4*128*(7+128+1) + 3*128 + 3

bool fail(ModelError& e, std::string_view field, std::string_view reason, int index = -1) {
  e = ModelError{field, reason, index};
  return false;
}

std::size_t count_for(std::uint8_t kind, int hidden, int output_delays, int input_delays) {
  if (kind == static_cast<std::uint8_t>(Kind::narx))
    return narx_layout(hidden, output_delays, input_delays).count;
  if (kind == static_cast<std::uint8_t>(Kind::lstm)) return lstm_layout(hidden).count;
  return 0;
}

bool check_dimensions(std::uint8_t kind, int hidden, int output_delays, int input_delays, ModelError& error) {
  if (kind == static_cast<std::uint8_t>(Kind::narx)) {
    if (hidden < 1) return fail(error, "hidden", "is zero");
    if (hidden > kMaxNarxHidden) return fail(error, "hidden", "exceeds 64 for a NARX");
    if (output_delays < 1 || output_delays > kMaxDelays)
      return fail(error, "output_delays", "must be in 1..8 for a NARX");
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

// The normalisation block in file order: input offset, input scale, output offset, output scale.
template <typename Get>
bool check_normalisation(Get get, ModelError& error) {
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
  return true;
}

double norm_value(const Model& m, int n) {
  if (n < kInputs) return m.input_norm.offset[n];
  n -= kInputs;
  if (n < kInputs) return m.input_norm.scale[n];
  n -= kInputs;
  if (n < kOutputs) return m.output_norm.offset[n];
  return m.output_norm.scale[n - kOutputs];
}

// Writes the serialized model into a sink (`put(bytes, n)`), in order; returns the bytes written. The model
// has passed check(). One writer for serialize() and fingerprint(), so the two cannot disagree.
template <typename Sink>
std::size_t write_model(const Model& m, Sink& sink) {
  std::uint8_t h[kHeaderBytes] = {};
  std::memcpy(h + kOffMagic, kMagic.data(), kMagic.size());
  put_u16(h + kOffVersion, kVersion);
  h[kOffKind] = static_cast<std::uint8_t>(m.kind);
  h[kOffReserved8] = 0;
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
  for (int n = 0; n < 2 * (kInputs + kOutputs); ++n) {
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
  return kOffWeights + count * 8 + 4;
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

}  // namespace

std::size_t Model::weight_count() const {
  return count_for(static_cast<std::uint8_t>(kind), hidden, output_delays, input_delays);
}

bool check(const Model& m, ModelError& error) {
  if (!check_dimensions(static_cast<std::uint8_t>(m.kind), m.hidden, m.output_delays, m.input_delays, error))
    return false;
  if (!check_dt(m.dt_us, error)) return false;
  if (!check_normalisation([&](int n) { return norm_value(m, n); }, error)) return false;
  const std::size_t count = m.weight_count();
  for (std::size_t i = 0; i < count; ++i)
    if (!std::isfinite(m.weights[i]))
      return fail(error, "weights", "is not a finite number", static_cast<int>(i));
  return true;
}

std::size_t serialized_size(const Model& m) {
  ModelError ignored;
  if (!check_dimensions(static_cast<std::uint8_t>(m.kind), m.hidden, m.output_delays, m.input_delays,
                        ignored))
    return 0;
  return kOffWeights + m.weight_count() * 8 + 4;
}

std::size_t serialize(const Model& m, std::span<std::uint8_t> out) {
  ModelError ignored;
  if (!check(m, ignored)) return 0;
  if (out.size() < serialized_size(m)) return 0;
  SpanSink sink{out.data()};
  return write_model(m, sink);
}

bool parse(std::span<const std::uint8_t> bytes, Model& out, ModelError& error) {
  // Pass 1: check everything without touching `out`.
  if (bytes.size() < kOffWeights + 4) return fail(error, "size", "shorter than the model header");
  if (bytes.size() > kMaxBytes) return fail(error, "size", "larger than the largest model (LSTM-128)");
  const std::uint8_t* p = bytes.data();
  if (std::memcmp(p + kOffMagic, kMagic.data(), kMagic.size()) != 0)
    return fail(error, "magic", "not a lancio model (expected LNCM)");
  if (get_u16(p + kOffVersion) != kVersion)
    return fail(error, "version", "unsupported model version (expected 1)");
  const std::uint8_t kind = p[kOffKind];
  if (kind != static_cast<std::uint8_t>(Kind::narx) && kind != static_cast<std::uint8_t>(Kind::lstm))
    return fail(error, "kind", "must be narx (1) or lstm (2)");
  if (p[kOffReserved8] != 0 || get_u16(p + kOffReserved16) != 0)
    return fail(error, "reserved", "must be zero");
  if (get_u16(p + kOffInputs) != kInputs) return fail(error, "inputs", "must be 7 (the arm's joints)");
  if (get_u16(p + kOffOutputs) != kOutputs) return fail(error, "outputs", "must be 3 (the palm's xyz)");
  const std::uint16_t hidden = get_u16(p + kOffHidden);
  const std::uint16_t output_delays = get_u16(p + kOffOutputDelays);
  const std::uint16_t input_delays = get_u16(p + kOffInputDelays);
  if (!check_dimensions(kind, hidden, output_delays, input_delays, error)) return false;
  const std::size_t count = count_for(kind, hidden, output_delays, input_delays);
  if (get_u32(p + kOffWeightCount) != count)
    return fail(error, "weight_count", "does not match the dimensions");
  if (bytes.size() != kOffWeights + count * 8 + 4)
    return fail(error, "size", "does not match the dimensions");
  const std::size_t body = bytes.size() - 4;
  if (crc32(bytes.first(body)) != get_u32(p + body)) return fail(error, "crc", "does not match the contents");
  const std::uint32_t dt_us = get_u32(p + kOffDt);
  if (!check_dt(dt_us, error)) return false;
  if (!check_normalisation([&](int n) { return get_f64(p + kOffNorm + 8 * static_cast<std::size_t>(n)); },
                           error))
    return false;
  for (std::size_t i = 0; i < count; ++i)
    if (!std::isfinite(get_f64(p + kOffWeights + 8 * i)))
      return fail(error, "weights", "is not a finite number", static_cast<int>(i));

  // Pass 2: decode.
  out.kind = static_cast<Kind>(kind);
  out.hidden = hidden;
  out.output_delays = output_delays;
  out.input_delays = input_delays;
  out.dt_us = dt_us;
  const std::uint8_t* q = p + kOffNorm;
  for (int i = 0; i < kInputs; ++i, q += 8) out.input_norm.offset[i] = get_f64(q);
  for (int i = 0; i < kInputs; ++i, q += 8) out.input_norm.scale[i] = get_f64(q);
  for (int i = 0; i < kOutputs; ++i, q += 8) out.output_norm.offset[i] = get_f64(q);
  for (int i = 0; i < kOutputs; ++i, q += 8) out.output_norm.scale[i] = get_f64(q);
  for (std::size_t i = 0; i < count; ++i, q += 8) out.weights[i] = get_f64(q);
  return true;
}

std::uint64_t fingerprint(const Model& m) {
  ModelError ignored;
  if (!check(m, ignored)) return 0;
  HashSink sink;
  write_model(m, sink);
  return sink.hash == 0 ? 1 : sink.hash;
}

std::uint64_t fingerprint(std::span<const std::uint8_t> serialized) {
  const std::uint64_t h = fnv1a(kFnvOffset, serialized.data(), serialized.size());
  return h == 0 ? 1 : h;
}

}  // namespace lancio::model
