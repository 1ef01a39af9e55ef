// Model format: round trip, fingerprint, and one refusal per field, each naming the field and changing
// nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <vector>

#include "lancio/common/crc32.hpp"
#include "lancio/common/model.hpp"

namespace lancio::model {
namespace {

// Byte offsets of the version-1 layout (model.hpp), restated here so a layout change breaks the test.
constexpr std::size_t kOffKind = 6, kOffHidden = 12, kOffOutputDelays = 14, kOffInputDelays = 16, kOffDt = 20,
                      kOffWeightCount = 24, kOffInputScale = 28 + 7 * 8, kOffOutputOffset = 28 + 14 * 8,
                      kOffOutputScale = 28 + 17 * 8, kOffWeights = 188;

std::unique_ptr<Model> sample_model(Kind kind, int hidden, int ny = 0, int nu = 0) {
  auto m = std::make_unique<Model>();
  m->kind = kind;
  m->hidden = static_cast<std::uint16_t>(hidden);
  m->output_delays = static_cast<std::uint16_t>(ny);
  m->input_delays = static_cast<std::uint16_t>(nu);
  m->dt_us = 10000;
  for (int j = 0; j < kInputs; ++j) {
    m->input_norm.offset[j] = 0.1 * j - 0.2;
    m->input_norm.scale[j] = 10.0 + j;
  }
  m->output_norm.offset = {0.1141, 0.5582, 0.2639};
  m->output_norm.scale = {0.05, 0.07, 0.06};
  for (std::size_t i = 0; i < m->weight_count(); ++i)
    m->weights[i] = std::sin(0.37 * static_cast<double>(i)) * 0.5;
  return m;
}

std::vector<std::uint8_t> bytes_of(const Model& m) {
  std::vector<std::uint8_t> bytes(serialized_size(m));
  EXPECT_EQ(serialize(m, bytes), bytes.size());
  return bytes;
}

void put_u16(std::vector<std::uint8_t>& b, std::size_t at, std::uint16_t v) {
  b[at] = static_cast<std::uint8_t>(v);
  b[at + 1] = static_cast<std::uint8_t>(v >> 8);
}
void put_u32(std::vector<std::uint8_t>& b, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_f64(std::vector<std::uint8_t>& b, std::size_t at, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  for (int i = 0; i < 8; ++i) b[at + i] = static_cast<std::uint8_t>(bits >> (8 * i));
}

// Rewrites the trailing CRC after a deliberate edit, so the check under test is the field's own.
void reseal(std::vector<std::uint8_t>& bytes) {
  put_u32(bytes, bytes.size() - 4, crc32(std::span<const std::uint8_t>(bytes.data(), bytes.size() - 4)));
}

// Parses bytes that must be refused: checks the field named and that the output was not touched.
void expect_refused(const std::vector<std::uint8_t>& bytes, std::string_view field, const char* what,
                    int index = -2) {
  auto out = std::make_unique<Model>();
  out->hidden = 7;  // markers: parse must not touch out on failure
  out->weights[0] = 42.0;
  ModelError error;
  EXPECT_FALSE(parse(bytes, *out, error)) << what;
  EXPECT_EQ(error.field, field) << what << " (reason: " << error.reason << ")";
  EXPECT_FALSE(error.reason.empty()) << what;
  if (index != -2) {
    EXPECT_EQ(error.index, index) << what;
  }
  EXPECT_EQ(out->hidden, 7) << what;
  EXPECT_EQ(out->weights[0], 42.0) << what;
}

TEST(ModelFormat, CapacityMatchesTheLargestLstm) {
  // An LSTM-128 with the command integral: W_ih takes 14 inputs.
  EXPECT_EQ(kMaxWeights, 4u * 128 * (14 + 128 + 1) + 3 * 128 + 3);
  EXPECT_EQ(kMaxWeights, lstm_layout(kMaxLstmHidden, true).count);
  EXPECT_EQ(kMaxNetworkBytes, 188 + 2 * 7 * 8 + kMaxWeights * 8 + 4);  // with the integral normalisation
  EXPECT_EQ(kMaxBytes, kMaxNetworkBytes + 12 + 64 * 1024);             // and the largest attachment
  EXPECT_EQ(narx_layout(64, 8, 8).count, 64u * 80 + 64 + 3 * 64 + 3);
  EXPECT_LT(narx_layout(64, 8, 8).count, kMaxWeights);
}

TEST(ModelFormat, NarxRoundTripKeepsEveryField) {
  const auto m = sample_model(Kind::narx, 20, 2, 3);
  const auto bytes = bytes_of(*m);
  EXPECT_EQ(bytes.size(), kOffWeights + narx_layout(20, 2, 3).count * 8 + 4);
  auto back = std::make_unique<Model>();
  ModelError error;
  ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
  EXPECT_EQ(back->kind, Kind::narx);
  EXPECT_EQ(back->hidden, 20);
  EXPECT_EQ(back->output_delays, 2);
  EXPECT_EQ(back->input_delays, 3);
  EXPECT_EQ(back->dt_us, 10000u);
  EXPECT_EQ(back->input_norm.offset, m->input_norm.offset);
  EXPECT_EQ(back->input_norm.scale, m->input_norm.scale);
  EXPECT_EQ(back->output_norm.offset, m->output_norm.offset);
  EXPECT_EQ(back->output_norm.scale, m->output_norm.scale);
  ASSERT_EQ(back->weight_count(), m->weight_count());
  for (std::size_t i = 0; i < m->weight_count(); ++i) ASSERT_EQ(back->weights[i], m->weights[i]) << i;
  EXPECT_EQ(bytes_of(*back), bytes);
}

TEST(ModelFormat, LstmRoundTripAtMaximumSize) {
  const auto m = sample_model(Kind::lstm, kMaxLstmHidden);
  const auto bytes = bytes_of(*m);
  EXPECT_EQ(bytes.size(), 188 + lstm_layout(kMaxLstmHidden).count * 8 + 4);
  auto back = std::make_unique<Model>();
  ModelError error;
  ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
  EXPECT_EQ(back->kind, Kind::lstm);
  EXPECT_EQ(back->hidden, 128);
  EXPECT_EQ(back->output_delays, 0);
  EXPECT_EQ(back->input_delays, 0);
  EXPECT_EQ(std::memcmp(back->weights.data(), m->weights.data(), m->weight_count() * sizeof(double)), 0);
  EXPECT_EQ(bytes_of(*back), bytes);
}

TEST(ModelFormat, WeightViewsFollowTheDocumentedRowMajorLayout) {
  auto m = sample_model(Kind::narx, 5, 2, 1);  // R = 3*2 + 7 = 13
  const NarxWeights w = narx_weights(static_cast<const Model&>(*m));
  EXPECT_EQ(w.w1.rows(), 5);
  EXPECT_EQ(w.w1.cols(), 13);
  EXPECT_EQ(w.w1(2, 4), m->weights[2 * 13 + 4]);
  EXPECT_EQ(w.b1(3), m->weights[5 * 13 + 3]);
  EXPECT_EQ(w.w2(1, 2), m->weights[5 * 13 + 5 + 1 * 5 + 2]);
  EXPECT_EQ(w.b2(2), m->weights[5 * 13 + 5 + 15 + 2]);
  narx_weights(*m).b2(0) = 9.0;
  EXPECT_EQ(m->weights[5 * 13 + 5 + 15], 9.0);

  auto l = sample_model(Kind::lstm, 4);
  const LstmWeights v = lstm_weights(static_cast<const Model&>(*l));
  EXPECT_EQ(v.w_ih(5, 6), l->weights[5 * 7 + 6]);
  EXPECT_EQ(v.w_hh(15, 3), l->weights[16 * 7 + 15 * 4 + 3]);
  EXPECT_EQ(v.b(9), l->weights[16 * 7 + 64 + 9]);
  EXPECT_EQ(v.w_out(2, 1), l->weights[16 * 7 + 64 + 16 + 2 * 4 + 1]);
  EXPECT_EQ(v.b_out(1), l->weights[16 * 7 + 64 + 16 + 12 + 1]);
}

TEST(ModelFormat, FingerprintIsOverTheSerializedBytes) {
  auto m = sample_model(Kind::narx, 20, 2, 2);
  const auto bytes = bytes_of(*m);
  const std::uint64_t f = fingerprint(*m);
  EXPECT_NE(f, 0u);
  EXPECT_EQ(f, fingerprint(bytes));
  // FNV-1a 64 by hand.
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (std::uint8_t b : bytes) h = (h ^ b) * 0x100000001b3ull;
  EXPECT_EQ(f, h);
  m->weights[17] = std::nextafter(m->weights[17], 1.0);  // one ulp
  EXPECT_NE(fingerprint(*m), f);
  auto lstm = sample_model(Kind::lstm, 41);
  EXPECT_EQ(fingerprint(*lstm), fingerprint(bytes_of(*lstm)));
  m->weights[3] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(fingerprint(*m), 0u);  // an invalid model has no fingerprint
}

TEST(ModelFormat, SerializeRefusesAnInvalidModelOrASmallBuffer) {
  auto m = sample_model(Kind::lstm, 41);
  std::vector<std::uint8_t> small(serialized_size(*m) - 1);
  EXPECT_EQ(serialize(*m, small), 0u);
  m->hidden = 129;
  std::vector<std::uint8_t> big(kMaxBytes + 64);
  EXPECT_EQ(serialized_size(*m), 0u);
  EXPECT_EQ(serialize(*m, big), 0u);
  m = sample_model(Kind::lstm, 41);
  m->output_norm.scale[1] = 0.0;
  EXPECT_EQ(serialize(*m, big), 0u);
  ModelError error;
  EXPECT_FALSE(check(*m, error));
  EXPECT_EQ(error.field, "output_scale");
  EXPECT_EQ(error.index, 1);
}

TEST(ModelFormat, RefusesEachBadHeaderFieldByNameAndLeavesTheOutputUntouched) {
  const auto narx = bytes_of(*sample_model(Kind::narx, 20, 2, 2));
  const auto lstm = bytes_of(*sample_model(Kind::lstm, 41));
  struct Case {
    const char* what;
    const std::vector<std::uint8_t>* base;
    std::size_t offset;
    std::uint16_t value;  // written as u16 (the low byte only for u8 fields)
    bool u8;
    const char* field;
  };
  const Case cases[] = {
      {"magic", &narx, 3, 'P', true, "magic"},
      {"version 0", &narx, 4, 0, false, "version"},
      {"version 3", &narx, 4, 3, false, "version"},
      {"kind 0", &narx, kOffKind, 0, true, "kind"},
      {"kind 3", &narx, kOffKind, 3, true, "kind"},
      {"flags in a version 1 model", &narx, 7, 1, true, "flags"},
      {"reserved u16", &lstm, 18, 0x100, false, "reserved"},
      {"inputs", &narx, 8, 6, false, "inputs"},
      {"outputs", &lstm, 10, 2, false, "outputs"},
      {"narx hidden 0", &narx, kOffHidden, 0, false, "hidden"},
      {"narx hidden beyond 64", &narx, kOffHidden, 65, false, "hidden"},
      {"lstm hidden beyond 128", &lstm, kOffHidden, 129, false, "hidden"},
      {"lstm hidden huge", &lstm, kOffHidden, 0xFFFF, false, "hidden"},
      {"output delays beyond 8", &narx, kOffOutputDelays, 9, false, "output_delays"},
      {"output delays 0", &narx, kOffOutputDelays, 0, false, "output_delays"},
      {"input delays beyond 8", &narx, kOffInputDelays, 9, false, "input_delays"},
      {"input delays 0", &narx, kOffInputDelays, 0, false, "input_delays"},
      {"lstm with output delays", &lstm, kOffOutputDelays, 1, false, "output_delays"},
      {"lstm with input delays", &lstm, kOffInputDelays, 2, false, "input_delays"},
      {"narx hidden changed (weight count then disagrees)", &narx, kOffHidden, 21, false, "weight_count"},
      {"weight count", &narx, kOffWeightCount, 5, false, "weight_count"},
      {"dt 0", &narx, kOffDt, 0, false, "dt_us"},
  };
  for (const auto& c : cases) {
    auto bytes = *c.base;
    if (c.u8)
      bytes[c.offset] = static_cast<std::uint8_t>(c.value);
    else
      put_u16(bytes, c.offset, c.value);
    if (c.offset == kOffDt) put_u16(bytes, kOffDt + 2, 0);
    reseal(bytes);
    expect_refused(bytes, c.field, c.what);
  }
}

// Version 2: the command-integral flag and its normalisation, and the host attachment.
TEST(ModelFormat, CommandIntegralRoundTripsAsVersionTwo) {
  auto m = sample_model(Kind::narx, 16, 3, 2);
  const auto plain = bytes_of(*m);
  EXPECT_EQ(plain[4], 1) << "a model without version-2 features is written as version 1";
  m->command_integral = true;
  for (int j = 0; j < kInputs; ++j) {
    m->integral_norm.offset[j] = 0.5 * j;
    m->integral_norm.scale[j] = 3.0 + j;
  }
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = std::cos(0.11 * static_cast<double>(i));
  EXPECT_EQ(m->weight_count(), narx_layout(16, 3, 2).count + 16 * 7);
  const auto bytes = bytes_of(*m);
  EXPECT_EQ(bytes[4], 2);
  EXPECT_EQ(bytes[7], kFlagCommandIntegral);
  EXPECT_EQ(bytes.size(), kOffWeights + 112 + m->weight_count() * 8 + 4);
  auto back = std::make_unique<Model>();
  ModelError error;
  ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
  EXPECT_TRUE(back->command_integral);
  EXPECT_EQ(back->integral_norm.offset, m->integral_norm.offset);
  EXPECT_EQ(back->integral_norm.scale, m->integral_norm.scale);
  EXPECT_EQ(bytes_of(*back), bytes);
  EXPECT_EQ(fingerprint(*back), fingerprint(bytes));
  EXPECT_NE(fingerprint(*back), fingerprint(plain));

  auto bad = bytes;
  put_f64(bad, kOffWeights + 7 * 8, 0.0);  // the first integral scale
  reseal(bad);
  expect_refused(bad, "integral_scale", "integral scale 0", 0);
  bad = bytes;
  bad[7] = 0x03;
  reseal(bad);
  expect_refused(bad, "flags", "unknown flag bit");
  // The flag changes an LSTM's weight count (W_ih takes 14 columns): setting it on a plain LSTM's bytes is
  // refused on the count.
  auto lstm = bytes_of(*sample_model(Kind::lstm, 8));
  put_u16(lstm, 4, 2);
  lstm[7] = kFlagCommandIntegral;
  reseal(lstm);
  expect_refused(lstm, "weight_count",
                 "an LSTM flagged for the command integral with a plain LSTM's weights");
}

TEST(ModelFormat, AnLstmWithTheCommandIntegralRoundTripsAsVersionTwo) {
  auto m = sample_model(Kind::lstm, 8);
  m->command_integral = true;
  for (int j = 0; j < kInputs; ++j) m->integral_norm.scale[j] = 2.0 + j;
  EXPECT_EQ(m->weight_count(), lstm_layout(8).count + 4 * 8 * 7);
  EXPECT_EQ(m->lstm().inputs, 14);
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = std::sin(0.07 * static_cast<double>(i));
  const auto bytes = bytes_of(*m);
  EXPECT_EQ(bytes[4], 2);
  EXPECT_EQ(bytes[7], kFlagCommandIntegral);
  auto back = std::make_unique<Model>();
  ModelError error;
  ASSERT_TRUE(parse(bytes, *back, error)) << error.field << ": " << error.reason;
  EXPECT_TRUE(back->command_integral);
  EXPECT_EQ(back->kind, Kind::lstm);
  EXPECT_EQ(back->integral_norm.scale, m->integral_norm.scale);
  EXPECT_EQ(bytes_of(*back), bytes);
}

TEST(ModelFormat, AttachmentRoundTripsAndIsNotPartOfTheFingerprint) {
  const auto m = sample_model(Kind::narx, 10, 2, 2);
  const auto plain = bytes_of(*m);
  const std::string text = R"({"throw_calibration":{"w":[1,2,3]}})";
  const std::span<const std::uint8_t> att(reinterpret_cast<const std::uint8_t*>(text.data()), text.size());
  std::vector<std::uint8_t> bytes(serialized_size(*m, att));
  ASSERT_EQ(bytes.size(), plain.size() + 12 + text.size());
  ASSERT_EQ(serialize(*m, bytes, att), bytes.size());
  EXPECT_EQ(bytes[4], 2) << "an attachment needs version 2";
  auto back = std::make_unique<Model>();
  ModelError error;
  std::span<const std::uint8_t> got;
  ASSERT_TRUE(parse(bytes, *back, error, &got)) << error.field << ": " << error.reason;
  EXPECT_EQ(std::string(got.begin(), got.end()), text);
  EXPECT_EQ(fingerprint(*back), fingerprint(*m));  // calibrating a model keeps its identity
  EXPECT_EQ(fingerprint(*back), fingerprint(plain));
  ASSERT_TRUE(parse(plain, *back, error, &got));
  EXPECT_TRUE(got.empty());

  auto bad = bytes;
  bad[bad.size() - 6] ^= 0x01;  // inside the attachment's text
  expect_refused(bad, "attachment", "attachment CRC");
  bad = bytes;
  bad.push_back(0);
  expect_refused(bad, "attachment", "a byte after the attachment");
  bad = plain;
  put_u16(bad, 4, 2);
  reseal(bad);
  bad.insert(bad.end(), {'J', 'U', 'N', 'K', 0, 0, 0, 0, 0, 0, 0, 0});
  expect_refused(bad, "attachment", "bytes after the model that are no attachment");
  bad = plain;
  bad.insert(bad.end(), bytes.begin() + static_cast<std::ptrdiff_t>(plain.size()), bytes.end());
  expect_refused(bad, "size", "an attachment on a version 1 model");
  const std::vector<std::uint8_t> huge(kMaxAttachmentBytes + 1, 'x');
  EXPECT_EQ(serialized_size(*m, huge), 0u);
  std::vector<std::uint8_t> out(plain.size() + huge.size() + 12);
  EXPECT_EQ(serialize(*m, out, huge), 0u);
}

TEST(ModelFormat, RefusesBadSizesAndCorruption) {
  const auto bytes = bytes_of(*sample_model(Kind::narx, 20, 2, 2));
  expect_refused(std::vector<std::uint8_t>(bytes.begin(), bytes.begin() + 100), "size",
                 "shorter than the header");
  expect_refused(std::vector<std::uint8_t>(bytes.begin(), bytes.end() - 8), "size", "a weight short");
  auto longer = bytes;
  longer.insert(longer.end() - 4, 8, 0);
  reseal(longer);
  expect_refused(longer, "size", "a weight too many");
  expect_refused(std::vector<std::uint8_t>(kMaxBytes + 1, 0), "size", "larger than the largest model");
  auto flipped = bytes;
  flipped[kOffWeights + 77] ^= 0x10;
  expect_refused(flipped, "crc", "a flipped weight bit");
  auto crc = bytes;
  crc.back() ^= 0x01;
  expect_refused(crc, "crc", "a flipped CRC bit");
}

TEST(ModelFormat, RefusesNonFiniteNumbersAndBadScales) {
  const auto base = bytes_of(*sample_model(Kind::lstm, 41));
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  struct Case {
    const char* what;
    std::size_t offset;
    double value;
    const char* field;
    int index;
  };
  const std::size_t count = lstm_layout(41).count;
  const Case cases[] = {
      {"input offset NaN", 28 + 3 * 8, nan, "input_offset", 3},
      {"input scale 0", kOffInputScale + 6 * 8, 0.0, "input_scale", 6},
      {"input scale negative", kOffInputScale, -1.0, "input_scale", 0},
      {"input scale inf", kOffInputScale + 8, inf, "input_scale", 1},
      {"output offset inf", kOffOutputOffset + 16, -inf, "output_offset", 2},
      {"output scale NaN", kOffOutputScale + 8, nan, "output_scale", 1},
      {"first weight NaN", kOffWeights, nan, "weights", 0},
      {"a weight inf", kOffWeights + 1234 * 8, inf, "weights", 1234},
      {"last weight -inf", kOffWeights + (count - 1) * 8, -inf, "weights", static_cast<int>(count - 1)},
  };
  for (const auto& c : cases) {
    auto bytes = base;
    put_f64(bytes, c.offset, c.value);
    reseal(bytes);
    expect_refused(bytes, c.field, c.what, c.index);
  }
  // The same checks on a model in memory.
  auto m = sample_model(Kind::narx, 3, 1, 1);
  m->weights[m->weight_count() - 1] = nan;
  ModelError error;
  EXPECT_FALSE(check(*m, error));
  EXPECT_EQ(error.field, "weights");
  EXPECT_EQ(error.index, static_cast<int>(m->weight_count() - 1));
}

}  // namespace
}  // namespace lancio::model
