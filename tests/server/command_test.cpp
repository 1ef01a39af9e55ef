// common/command.hpp: message round trips, malformed messages refused by name, HMAC tags, sequences, keys.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "test_support.hpp"

namespace lancio::test {
namespace {

using namespace lancio::command;

std::vector<std::uint8_t> message(Type type, std::uint64_t seq, std::span<const std::uint8_t> payload,
                                  bool sign = false) {
  Header h;
  h.type = type;
  h.sequence = seq;
  h.payload_length = static_cast<std::uint32_t>(payload.size());
  h.flags = sign ? kFlagSigned : 0;
  std::vector<std::uint8_t> out(message_size(h));
  EXPECT_EQ(write_message(h, payload, out), out.size());
  if (sign) rt::auth::sign(test_key(), signing_input(out), tag_of(out));
  return out;
}

CommandError parse_error(std::span<const std::uint8_t> bytes) {
  MessageView m;
  CommandError e;
  EXPECT_FALSE(parse_message(bytes, m, e));
  return e;
}

TEST(CommandFormat, HeaderRoundTrip) {
  const auto msg = message(Type::start, 0x0102030405060708ull, {});
  ASSERT_EQ(msg.size(), kHeaderBytes);
  EXPECT_EQ(std::string(msg.begin(), msg.begin() + 4), "LNCC");
  MessageView m;
  CommandError e;
  ASSERT_TRUE(parse_message(msg, m, e)) << e.field << ": " << e.reason;
  EXPECT_EQ(m.header.type, Type::start);
  EXPECT_EQ(m.header.sequence, 0x0102030405060708ull);
  EXPECT_FALSE(m.header.is_signed());
  EXPECT_TRUE(m.tag.empty());
  EXPECT_EQ(msg[8], 0x08);  // little-endian sequence
}

TEST(CommandFormat, UploadRoundTripWithInlineModelAndReference) {
  LANCIO_REQUIRE_HMAC();
  const auto plan = bytes_of(*sample_plan());
  const auto model = bytes_of(*sample_model());
  for (auto source : {ModelSource::none, ModelSource::inline_bytes, ModelSource::reference}) {
    const auto payload = upload_payload(plan, source, model, 0xABCDEFull);
    const auto msg = message(Type::upload, 9, payload, true);
    MessageView m;
    CommandError e;
    ASSERT_TRUE(parse_message(msg, m, e)) << e.field << ": " << e.reason;
    EXPECT_EQ(m.tag.size(), kTagBytes);
    EXPECT_TRUE(rt::auth::verify(test_key(), m.signing_input, m.tag));
    UploadView u;
    ASSERT_TRUE(parse_upload(m.payload, u, e));
    EXPECT_EQ(u.model_source, source);
    EXPECT_TRUE(std::equal(u.plan.begin(), u.plan.end(), plan.begin(), plan.end()));
    if (source == ModelSource::inline_bytes) {
      EXPECT_TRUE(std::equal(u.model.begin(), u.model.end(), model.begin(), model.end()));
    }
    if (source == ModelSource::reference) {
      EXPECT_EQ(u.model_reference, 0xABCDEFull);
    }
    auto back = std::make_unique<plan::Plan>();
    plan::PlanError pe;
    EXPECT_TRUE(plan::parse(u.plan, *back, pe));
  }
}

TEST(CommandFormat, LargestUploadFits) {
  auto p = sample_plan(plan::kMaxSteps);
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::lstm;
  m->hidden = model::kMaxLstmHidden;
  const auto pb = bytes_of(*p), mb = bytes_of(*m);
  ASSERT_FALSE(mb.empty());
  const auto payload = upload_payload(pb, ModelSource::inline_bytes, mb);
  EXPECT_LE(payload.size(), kMaxPayload);
  MessageView v;
  CommandError e;
  EXPECT_TRUE(parse_message(message(Type::upload, 1, payload), v, e)) << e.field << ": " << e.reason;
}

TEST(CommandFormat, ResultStatusTelemetryRoundTrip) {
  std::array<std::uint8_t, 4 + kMaxReasonBytes> rb{};
  const auto n = write_result(Type::upload, ResultCode::invalid_plan, "plan crc: does not match", rb);
  ResultView r;
  CommandError e;
  ASSERT_TRUE(parse_result(std::span(rb).first(n), r, e));
  EXPECT_EQ(r.request, Type::upload);
  EXPECT_EQ(r.code, ResultCode::invalid_plan);
  EXPECT_EQ(r.reason, "plan crc: does not match");

  StatusInfo s;
  s.state = 4;
  s.fault = 9;
  s.has_plan = s.ball_known = true;
  s.tick = 123456789;
  s.plan_step = 17;
  s.plan_steps = 100;
  s.plan_fingerprint = 0xFEEDull;
  s.measured_palm = {0.1, 0.2, 0.3};
  s.ball = {1.0, 2.0, 3.0};
  set_text(s.state_name, "running");
  set_text(s.fault_reason, "a reason that is \x01 odd");
  std::array<std::uint8_t, kStatusBytes> sb{};
  ASSERT_EQ(write_status(s, sb), kStatusBytes);
  const auto msg = message(Type::status_report, 5, sb);
  MessageView m;
  ASSERT_TRUE(parse_message(msg, m, e)) << e.field << ": " << e.reason;
  StatusInfo back;
  ASSERT_TRUE(parse_status(m.payload, back, e));
  EXPECT_EQ(back.state, 4);
  EXPECT_EQ(back.fault, 9);
  EXPECT_TRUE(back.has_plan);
  EXPECT_FALSE(back.palm_valid);
  EXPECT_TRUE(back.ball_known);
  EXPECT_EQ(back.tick, 123456789u);
  EXPECT_EQ(back.plan_step, 17);
  EXPECT_EQ(back.plan_fingerprint, 0xFEEDull);
  EXPECT_EQ(back.measured_palm[2], 0.3);
  EXPECT_EQ(back.ball[1], 2.0);
  EXPECT_EQ(text_of(back.state_name), "running");
  EXPECT_EQ(text_of(back.fault_reason), "a reason that is ? odd");

  TelemetrySample t;
  t.tick = 42;
  t.time_ns = -5;
  t.plan_step = -1;
  t.flags = telemetry_flag::hand_opened | telemetry_flag::commands_sent;
  t.dropped = 3;
  t.commands[6] = -12.5;
  t.joint_deg[0] = 33.0;
  t.predicted_palm = {NAN, 0.5, 0.25};
  t.plan_palm[2] = 0.75;
  std::array<std::uint8_t, kTelemetryBytes> tb{};
  ASSERT_EQ(write_telemetry(t, tb), kTelemetryBytes);
  TelemetrySample tt;
  ASSERT_TRUE(parse_telemetry(tb, tt, e));
  EXPECT_EQ(tt.tick, 42u);
  EXPECT_EQ(tt.time_ns, -5);
  EXPECT_EQ(tt.plan_step, -1);
  EXPECT_EQ(tt.flags, t.flags);
  EXPECT_EQ(tt.dropped, 3u);
  EXPECT_EQ(tt.commands[6], -12.5);
  EXPECT_EQ(tt.joint_deg[0], 33.0);
  EXPECT_TRUE(std::isnan(tt.predicted_palm[0]));
  EXPECT_EQ(tt.plan_palm[2], 0.75);
}

// Stream version 2 carries the correction; version 1 (what subscribers older than it asked for) is the
// 248-byte record as it was, and reads with the correction NaN.
TEST(CommandFormat, TelemetryVersionsOneAndTwo) {
  TelemetrySample t;
  t.tick = 7;
  t.flags = telemetry_flag::corrected | telemetry_flag::commands_sent;
  t.ball = {1, 2, 3};
  t.correction = {0.5, -1.5, 0, 0, 0, 0, 2.25};
  t.reference = {0.1, 0.6, 0.3};
  std::array<std::uint8_t, kTelemetryBytes> v2{};
  std::array<std::uint8_t, kTelemetryBytesV1> v1{};
  ASSERT_EQ(write_telemetry(t, v2), kTelemetryBytes);
  ASSERT_EQ(write_telemetry(t, v1, 1), kTelemetryBytesV1);
  EXPECT_EQ(write_telemetry(t, v2, 3), 0u);
  EXPECT_EQ(write_telemetry(t, v1, 2), 0u);                   // too small for version 2
  EXPECT_TRUE(std::equal(v1.begin(), v1.end(), v2.begin()));  // version 2 extends version 1
  CommandError e;
  TelemetrySample a, b;
  ASSERT_TRUE(parse_telemetry(v2, a, e));
  EXPECT_EQ(a.correction, t.correction);
  EXPECT_EQ(a.reference, t.reference);
  EXPECT_EQ(a.flags, t.flags);
  ASSERT_TRUE(parse_telemetry(v1, b, e));
  EXPECT_EQ(b.ball, t.ball);
  for (double c : b.correction) EXPECT_TRUE(std::isnan(c));
  for (double r : b.reference) EXPECT_TRUE(std::isnan(r));
  EXPECT_FALSE(parse_telemetry(std::span<const std::uint8_t>(v2.data(), 250), b, e));
  EXPECT_EQ(e.field, "payload_length");
  // Both sizes pass the message checks.
  for (const std::size_t n : {kTelemetryBytesV1, kTelemetryBytes}) {
    const auto m = message(Type::telemetry, 3, std::vector<std::uint8_t>(v2.begin(), v2.begin() + n));
    MessageView view;
    EXPECT_TRUE(parse_message(m, view, e)) << n << ": " << e.field << ": " << e.reason;
  }
}

TEST(CommandFormat, SubscribeTakesAnOptionalStreamVersion) {
  CommandError e;
  std::uint8_t version = 0;
  EXPECT_TRUE(parse_subscribe({}, version, e));
  EXPECT_EQ(version, 1);
  const std::uint8_t two[1] = {2}, three[1] = {3}, long_one[2] = {2, 0};
  EXPECT_TRUE(parse_subscribe(two, version, e));
  EXPECT_EQ(version, 2);
  EXPECT_FALSE(parse_subscribe(three, version, e));
  EXPECT_EQ(e.field, "subscribe.version");
  MessageView view;
  EXPECT_TRUE(parse_message(message(Type::subscribe, 1, two), view, e));
  EXPECT_FALSE(parse_message(message(Type::subscribe, 1, three), view, e));
  EXPECT_EQ(e.field, "subscribe.version");
  EXPECT_FALSE(parse_message(message(Type::subscribe, 1, long_one), view, e));
  EXPECT_EQ(e.field, "payload_length");
}

TEST(CommandFormat, MalformedMessagesAreRefusedByName) {
  const auto good = message(Type::status, 1, {});
  struct Case {
    const char* field;
    std::function<void(std::vector<std::uint8_t>&)> edit;
  };
  const std::vector<Case> cases = {
      {"magic", [](auto& b) { b[0] = 'X'; }},
      {"version", [](auto& b) { b[4] = 2; }},
      {"type", [](auto& b) { b[6] = 0x42; }},
      {"flags", [](auto& b) { b[7] = 0x80; }},
      {"reserved", [](auto& b) { b[21] = 1; }},
      {"payload_length", [](auto& b) { b[16] = 1; }},     // status takes no payload
      {"payload_length", [](auto& b) { b[18] = 0x11; }},  // > 1 MiB
      {"size", [](auto& b) { b.push_back(0); }},          // trailing byte
      {"size", [](auto& b) { b.resize(10); }},            // truncated header
  };
  for (const auto& c : cases) {
    auto b = good;
    c.edit(b);
    EXPECT_EQ(parse_error(b).field, c.field);
  }
  // Payload layouts.
  const auto plan = bytes_of(*sample_plan(5));
  auto up = upload_payload(plan);
  up.back() = 7;  // model_source
  EXPECT_EQ(parse_error(message(Type::upload, 1, up)).field, "model_source");
  up = upload_payload(plan);
  up.push_back(0);  // bytes after model_source none
  EXPECT_EQ(parse_error(message(Type::upload, 1, up)).field, "model");
  up = upload_payload(plan, ModelSource::reference, {}, 5);
  up.pop_back();
  EXPECT_EQ(parse_error(message(Type::upload, 1, up)).field, "model");
  up = upload_payload(plan);
  up[0] = 0, up[1] = 0, up[2] = 0, up[3] = 0;
  EXPECT_EQ(parse_error(message(Type::upload, 1, up)).field, "plan_length");

  std::array<std::uint8_t, 4 + kMaxReasonBytes> rb{};
  auto n = write_result(Type::start, ResultCode::refused, "why", rb);
  auto r = std::vector<std::uint8_t>(rb.begin(), rb.begin() + static_cast<std::ptrdiff_t>(n));
  r[4] = 0x07;
  EXPECT_EQ(parse_error(message(Type::result, 1, r)).field, "reason");
  r[4] = 'w', r[0] = static_cast<std::uint8_t>(Type::telemetry);
  EXPECT_EQ(parse_error(message(Type::result, 1, r)).field, "request");
  r[0] = 2, r[1] = 99;
  EXPECT_EQ(parse_error(message(Type::result, 1, r)).field, "code");
  r[1] = 6, r[2] = 5;
  EXPECT_EQ(parse_error(message(Type::result, 1, r)).field, "reason_length");
  n = write_result(Type::start, ResultCode::refused, "", rb);
  EXPECT_EQ(parse_error(message(Type::result, 1, std::span(rb).first(n))).field, "reason");

  StatusInfo s;
  std::array<std::uint8_t, kStatusBytes> sb{};
  write_status(s, sb);
  sb[136] = 'x', sb[137] = 0, sb[140] = 'y';
  EXPECT_EQ(parse_error(message(Type::status_report, 1, sb)).field, "status.state_name");
  write_status(s, sb);
  std::fill(sb.begin() + 192, sb.end(), 'a');
  EXPECT_EQ(parse_error(message(Type::status_report, 1, sb)).field, "status.fault_reason");
}

TEST(CommandFormat, NeededBytesFramesAStream) {
  LANCIO_REQUIRE_HMAC();
  const auto payload = upload_payload(bytes_of(*sample_plan(3)));
  const auto msg = message(Type::upload, 1, payload, true);
  CommandError e;
  EXPECT_EQ(needed_bytes(std::span(msg).first(0), e), kHeaderBytes);
  EXPECT_EQ(needed_bytes(std::span(msg).first(3), e), kHeaderBytes);
  EXPECT_EQ(needed_bytes(std::span(msg).first(kHeaderBytes), e), msg.size());
  EXPECT_EQ(needed_bytes(msg, e), msg.size());
  const std::vector<std::uint8_t> junk = {'L', 'N', 'X'};
  EXPECT_EQ(needed_bytes(junk, e), 0u);
  EXPECT_EQ(e.field, "magic");
}

TEST(CommandFormat, TagCoversHeaderAndPayload) {
  LANCIO_REQUIRE_HMAC();
  const auto payload = upload_payload(bytes_of(*sample_plan(3)));
  const auto msg = message(Type::upload, 77, payload, true);
  // Any single flipped bit in the signed part breaks the tag.
  std::mt19937 rng(1);
  for (int i = 0; i < 64; ++i) {
    auto b = msg;
    const std::size_t at = rng() % (b.size() - kTagBytes);
    b[at] ^= static_cast<std::uint8_t>(1u << (rng() % 8));
    EXPECT_FALSE(
        rt::auth::verify(test_key(), signing_input(b), std::span<const std::uint8_t>(b).last(kTagBytes)))
        << at;
  }
  EXPECT_TRUE(
      rt::auth::verify(test_key(), signing_input(msg), std::span<const std::uint8_t>(msg).last(kTagBytes)));
}

TEST(CommandFormat, SequenceWindowAcceptsStrictlyIncreasing) {
  SequenceWindow w;
  EXPECT_FALSE(w.accept(0));
  EXPECT_TRUE(w.accept(5));
  EXPECT_FALSE(w.accept(5));  // replay
  EXPECT_FALSE(w.accept(4));  // old
  EXPECT_TRUE(w.accept(6));
  EXPECT_EQ(w.last(), 6u);
}

TEST(CommandFormat, KeyFileContents) {
  Key k;
  CommandError e;
  std::vector<std::uint8_t> raw(32, 0xAB);
  ASSERT_TRUE(parse_key(raw, k, e));
  EXPECT_EQ(k[31], 0xAB);
  std::string hex(64, 'f');
  hex[0] = '0';
  hex += "\r\n";
  ASSERT_TRUE(parse_key(std::span(reinterpret_cast<const std::uint8_t*>(hex.data()), hex.size()), k, e));
  EXPECT_EQ(k[0], 0x0F);
  EXPECT_FALSE(parse_key(std::span(raw).first(31), k, e));
  EXPECT_NE(std::string(e.reason).find("too short"), std::string::npos);
  hex[5] = 'g';
  EXPECT_FALSE(parse_key(std::span(reinterpret_cast<const std::uint8_t*>(hex.data()), hex.size()), k, e));
  EXPECT_NE(std::string(e.reason).find("not hexadecimal"), std::string::npos);
  std::vector<std::uint8_t> longer(80, '1');
  EXPECT_FALSE(parse_key(longer, k, e));
  EXPECT_NE(std::string(e.reason).find("too long"), std::string::npos);
  EXPECT_TRUE(key_mode_problem(0100600).empty());
  EXPECT_TRUE(key_mode_problem(0100640).empty());
  EXPECT_FALSE(key_mode_problem(0100644).empty());
  EXPECT_FALSE(key_mode_problem(0100602).empty());
}

}  // namespace
}  // namespace lancio::test
