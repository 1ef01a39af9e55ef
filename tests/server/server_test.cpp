// The command server against a fake loop: uploads accepted and refused (limits, safety zone, CRC, model,
// HMAC, sequence) with their reason and the previous plan kept; TCP only with a key; socket mode and stale
// sockets; the telemetry stream.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include "lancio/rt/command_server.hpp"
#include "test_support.hpp"

namespace lancio::test {
namespace {

using command::ModelSource;
using command::ResultCode;
using command::Type;

class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store = std::make_unique<rt::PlanStore>();
    mailbox = std::make_unique<rt::Mailbox>(store.get());
    config.unix_path = dir.file("rt.sock");
    config.limits = test_limits();
    config.loop_timeout = std::chrono::milliseconds(1000);
  }
  void start_server(bool with_loop = true) {
    if (with_loop) loop = std::make_unique<FakeLoop>(*mailbox, *store);
    server = std::make_unique<rt::CommandServer>(config, *mailbox, *store);
    server->start();
  }
  std::string key_file() {
    const auto k = test_key();
    return write_file(dir.file("key"), k);
  }
  RawClient unix_client() { return RawClient::unix_socket(config.unix_path); }
  RawClient tcp_client() {
    auto c = RawClient::tcp(server->tcp_port());
    c.set_key(test_key());
    return c;
  }
  std::uint64_t active_fingerprint() const {
    return store->has_active() ? store->active().plan_fingerprint : 0;
  }

  TempDir dir;
  rt::CommandServerConfig config;
  std::unique_ptr<rt::PlanStore> store;
  std::unique_ptr<rt::Mailbox> mailbox;
  std::unique_ptr<FakeLoop> loop;
  std::unique_ptr<rt::CommandServer> server;
};

TEST_F(ServerTest, UploadOfAValidPlanIsAccepted) {
  start_server();
  auto c = unix_client();
  ASSERT_TRUE(c.connected());
  const auto plan = bytes_of(*sample_plan());
  const auto a = c.request(Type::upload, 1, upload_payload(plan));
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_EQ(a.result_sequence, 1u);
  EXPECT_TRUE(a.status.has_plan);
  EXPECT_EQ(a.status.plan_steps, 50);
  EXPECT_EQ(command::text_of(a.status.state_name), "ready");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(plan));
  EXPECT_FALSE(store->active().has_model);
}

TEST_F(ServerTest, SocketHasMode0660WhateverTheUmask) {
  const mode_t old = ::umask(0);
  start_server();
  ::umask(old);
  struct stat st {};
  ASSERT_EQ(::stat(config.unix_path.c_str(), &st), 0);
  EXPECT_TRUE(S_ISSOCK(st.st_mode));
  EXPECT_EQ(st.st_mode & 0777, 0660u);
  server->stop();
  EXPECT_NE(::stat(config.unix_path.c_str(), &st), 0) << "the socket file is removed at stop";
}

TEST_F(ServerTest, StaleSocketFileIsReplacedButALiveServerIsRefused) {
  start_server();
  // A second server on the same path: refused while the first one lives.
  rt::PlanStore store2;
  rt::Mailbox mailbox2(&store2);
  rt::CommandServer second(config, mailbox2, store2);
  try {
    second.start();
    FAIL() << "a second server started on a live socket";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("another live server"), std::string::npos) << e.what();
  }
  // A stale socket file (no server behind it) is removed and replaced.
  server.reset();
  {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, config.unix_path.c_str(), sizeof a.sun_path - 1);
    ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    ::close(fd);  // leaves the file behind
  }
  rt::CommandServer third(config, mailbox2, store2);
  EXPECT_NO_THROW(third.start());
  EXPECT_TRUE(unix_client().connected());
}

TEST_F(ServerTest, RefusesToRemoveAFileThatIsNotASocket) {
  write_file(config.unix_path, std::vector<std::uint8_t>{1, 2, 3});
  try {
    start_server();
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not a socket"), std::string::npos) << e.what();
  }
}

TEST_F(ServerTest, PlanAboveTheLimitsIsRefusedAndThePreviousPlanStays) {
  start_server();
  auto c = unix_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  const int handled = loop->handled.load();
  auto bad_plan = sample_plan(60);
  bad_plan->commands[12][3] = 80.0;  // limit 50 deg/s
  const auto a = c.request(Type::upload, 2, upload_payload(bytes_of(*bad_plan)));
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::invalid_plan);
  EXPECT_EQ(a.reason, "plan commands[12][3]: velocity above the joint's limit");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
  EXPECT_EQ(store->active().plan.steps, 50);
  EXPECT_EQ(loop->handled.load(), handled) << "a refused upload never reaches the loop";
  // The staged slot is free again: the next good upload goes through.
  const auto good2 = bytes_of(*sample_plan(70));
  EXPECT_EQ(c.request(Type::upload, 3, upload_payload(good2)).code, ResultCode::accepted);
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good2));
}

TEST_F(ServerTest, PlanLeavingTheSafetyZoneIsRefused) {
  start_server();
  auto c = unix_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  auto bad = sample_plan();
  bad->predicted_palm[20][1] = 0.30;  // below Y 0.47
  const auto a = c.request(Type::upload, 2, upload_payload(bytes_of(*bad)));
  EXPECT_EQ(a.code, ResultCode::invalid_plan);
  EXPECT_EQ(a.reason, "plan predicted_palm[20][1]: leaves the safety zone (Y)");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
}

TEST_F(ServerTest, PlanWithABadCrcIsRefused) {
  start_server();
  auto c = unix_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  auto bad = bytes_of(*sample_plan(40));
  bad[100] ^= 0x01;
  const auto a = c.request(Type::upload, 2, upload_payload(bad));
  EXPECT_EQ(a.code, ResultCode::invalid_plan);
  EXPECT_EQ(a.reason, "plan crc: does not match the contents");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
}

TEST_F(ServerTest, PlanWithTheWrongTickIsRefused) {
  start_server();
  auto c = unix_client();
  auto p = sample_plan();
  p->dt_us = 5000;
  const auto a = c.request(Type::upload, 1, upload_payload(bytes_of(*p)));
  EXPECT_EQ(a.code, ResultCode::invalid_plan);
  EXPECT_EQ(a.reason, "plan dt_us: differs from the controller's tick");
  EXPECT_FALSE(store->has_active());
}

TEST_F(ServerTest, LoopRefusalLeavesThePlanAndSaysWhy) {
  start_server();
  auto c = unix_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  loop->latch_fault();
  const auto a = c.request(Type::upload, 2, upload_payload(bytes_of(*sample_plan(30))));
  EXPECT_EQ(a.code, ResultCode::refused);
  EXPECT_EQ(a.reason, "fault latched: reset first");
  EXPECT_EQ(command::text_of(a.status.state_name), "fault");
  EXPECT_EQ(command::text_of(a.status.fault_name), "joint_limit");
  EXPECT_EQ(command::text_of(a.status.fault_reason), "joint 3 at 107.2 deg");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
  // Start is refused too; reset clears the fault.
  EXPECT_EQ(c.request(Type::start, 3).code, ResultCode::refused);
  EXPECT_EQ(c.request(Type::reset, 4).code, ResultCode::accepted);
  const auto s = c.request(Type::start, 5);
  EXPECT_EQ(s.code, ResultCode::accepted) << s.reason;
  EXPECT_EQ(command::text_of(s.status.state_name), "holding");
}

TEST_F(ServerTest, StatusAbortAndStartWithoutPlan) {
  start_server();
  auto c = unix_client();
  const auto st = c.request(Type::status, 1);
  ASSERT_TRUE(st.ok);
  EXPECT_EQ(st.code, ResultCode::accepted);
  EXPECT_FALSE(st.status.has_plan);
  const auto s = c.request(Type::start, 2);
  EXPECT_EQ(s.code, ResultCode::refused);
  EXPECT_EQ(s.reason, "no plan loaded");
  EXPECT_EQ(c.request(Type::abort, 3).code, ResultCode::accepted);
}

TEST_F(ServerTest, ModelInlineThenByReference) {
  start_server();
  auto c = unix_client();
  const auto m = sample_model();
  const auto mb = bytes_of(*m);
  auto p = sample_plan();
  p->model_fingerprint = model::fingerprint(mb);
  const auto pb = bytes_of(*p);
  // A reference to a model the controller does not have yet.
  auto a = c.request(Type::upload, 1, upload_payload(pb, ModelSource::reference, {}, p->model_fingerprint));
  EXPECT_EQ(a.code, ResultCode::invalid_model);
  EXPECT_NE(a.reason.find("upload it with the plan"), std::string::npos) << a.reason;
  // Inline.
  a = c.request(Type::upload, 2, upload_payload(pb, ModelSource::inline_bytes, mb));
  ASSERT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_TRUE(store->active().has_model);
  EXPECT_EQ(store->active().model.hidden, 4);
  // By reference, for the next plan made with the same model.
  auto p2 = sample_plan(80);
  p2->model_fingerprint = p->model_fingerprint;
  const auto pb2 = bytes_of(*p2);
  a = c.request(Type::upload, 3, upload_payload(pb2, ModelSource::reference, {}, p->model_fingerprint));
  ASSERT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_TRUE(store->active().has_model);
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(pb2));
}

TEST_F(ServerTest, AModelWithAnAttachmentIsThePlansModel) {
  // A calibrated model file carries its throw calibration after the CRC; the plan names the model (the
  // fingerprint leaves the attachment out), so the controller must accept the file for that plan.
  start_server();
  auto c = unix_client();
  const auto m = sample_model();
  const std::string text = R"({"throw_calibration": {}})";
  const std::span<const std::uint8_t> att(reinterpret_cast<const std::uint8_t*>(text.data()), text.size());
  std::vector<std::uint8_t> mb(model::serialized_size(*m, att));
  ASSERT_EQ(model::serialize(*m, mb, att), mb.size());
  auto p = sample_plan();
  p->model_fingerprint = model::fingerprint(*m);
  ASSERT_NE(p->model_fingerprint, model::fingerprint(mb));  // the file's hash is not the model's
  const auto a = c.request(Type::upload, 1, upload_payload(bytes_of(*p), ModelSource::inline_bytes, mb));
  ASSERT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_TRUE(store->active().has_model);
}

TEST_F(ServerTest, ModelThatIsNotThePlansIsRefused) {
  start_server();
  auto c = unix_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  const auto mb = bytes_of(*sample_model());
  auto p = sample_plan();
  p->model_fingerprint = 0x1234;
  auto a = c.request(Type::upload, 2, upload_payload(bytes_of(*p), ModelSource::inline_bytes, mb));
  EXPECT_EQ(a.code, ResultCode::invalid_model);
  EXPECT_NE(a.reason.find("does not match the plan's model_fingerprint"), std::string::npos) << a.reason;
  auto broken = mb;
  broken[30] ^= 0xFF;
  p->model_fingerprint = model::fingerprint(broken);
  a = c.request(Type::upload, 3, upload_payload(bytes_of(*p), ModelSource::inline_bytes, broken));
  EXPECT_EQ(a.code, ResultCode::invalid_model);
  EXPECT_EQ(a.reason, "model crc: does not match the contents");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
}

TEST_F(ServerTest, MalformedPayloadIsNamedAndTheConnectionStays) {
  start_server();
  auto c = unix_client();
  std::vector<std::uint8_t> payload = {0xFF, 0xFF, 0x00, 0x00, 0x00};  // plan_length runs past the payload
  const auto a = c.request(Type::upload, 1, payload);
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::malformed);
  EXPECT_EQ(a.reason, "plan_length: runs past the payload");
  EXPECT_EQ(c.request(Type::status, 2).code, ResultCode::accepted);
}

TEST_F(ServerTest, BadHeaderIsAnsweredThenTheConnectionCloses) {
  start_server();
  auto c = unix_client();
  ASSERT_TRUE(c.send_raw(std::vector<std::uint8_t>{'H', 'T', 'T', 'P', ' ', '/', ' '}));
  auto r = c.receive();
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->header.type, Type::result);
  EXPECT_EQ(r->result.code, ResultCode::malformed);
  EXPECT_EQ(r->result.reason, "magic: not a lancio command message (expected LNCC)");
  EXPECT_TRUE(c.closed_by_peer());
  // An oversized payload_length is refused from the header alone.
  auto c2 = unix_client();
  auto msg = c2.build(Type::status, 1, {});
  msg[16] = 0x00, msg[17] = 0x00, msg[18] = 0x20, msg[19] = 0x00;  // 2 MiB
  ASSERT_TRUE(c2.send_raw(msg));
  r = c2.receive();
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->result.reason, "payload_length: exceeds 1 MiB");
}

TEST_F(ServerTest, TcpIsRefusedWithoutAKey) {
  config.tcp_listen = "127.0.0.1:0";
  try {
    start_server();
    FAIL() << "TCP started without a key";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("TCP needs a key file"), std::string::npos) << e.what();
  }
}

TEST_F(ServerTest, KeyFileProblemsAreClearErrors) {
  LANCIO_REQUIRE_HMAC();
  config.tcp_listen = "127.0.0.1:0";
  auto expect_error = [&](const std::string& needle) {
    try {
      rt::CommandServer s(config, *mailbox, *store);
      s.start();
      ADD_FAILURE() << "started with key " << config.key_path;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  config.key_path = dir.file("missing");
  expect_error("cannot open");
  const auto k = test_key();
  config.key_path = write_file(dir.file("short"), std::span(k).first(16));
  expect_error("too short");
  config.key_path = write_file(dir.file("world"), k, 0644);
  expect_error("accessible by other users");
  // 64 hex characters and a newline work.
  std::string hex;
  for (auto b : k) {
    char buf[3];
    std::snprintf(buf, sizeof buf, "%02x", b);
    hex += buf;
  }
  hex += "\n";
  config.key_path =
      write_file(dir.file("hex"), std::span(reinterpret_cast<const std::uint8_t*>(hex.data()), hex.size()));
  start_server();
  auto c = tcp_client();
  EXPECT_EQ(c.request(Type::status, 1).code, ResultCode::accepted);
}

TEST_F(ServerTest, TcpSignedRequestsAcceptedAndAnswersSigned) {
  LANCIO_REQUIRE_HMAC();
  config.tcp_listen = "tcp:127.0.0.1:0";  // lancio-rt's --listen form
  config.key_path = key_file();
  start_server();
  ASSERT_NE(server->tcp_port(), 0);
  auto c = tcp_client();
  ASSERT_TRUE(c.connected());
  const auto plan = bytes_of(*sample_plan());
  const auto a = c.request(Type::upload, 1000, upload_payload(plan));
  EXPECT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_TRUE(a.signed_and_valid);
  EXPECT_EQ(a.result_sequence, 1000u);
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(plan));
}

TEST_F(ServerTest, TcpWrongTagAndUnsignedAreRefused) {
  LANCIO_REQUIRE_HMAC();
  config.tcp_listen = "127.0.0.1:0";
  config.key_path = key_file();
  start_server();
  auto c = tcp_client();
  const auto good = bytes_of(*sample_plan());
  ASSERT_EQ(c.request(Type::upload, 1, upload_payload(good)).code, ResultCode::accepted);
  // Wrong tag: one bit of the payload changed after signing.
  auto msg = c.build(Type::upload, 2, upload_payload(bytes_of(*sample_plan(20))));
  msg[command::kHeaderBytes + 10] ^= 0x01;
  ASSERT_TRUE(c.send_raw(msg));
  auto a = c.read_answer();
  EXPECT_EQ(a.code, ResultCode::unauthenticated);
  EXPECT_EQ(a.reason, "wrong HMAC tag");
  // Signed with another key.
  RawClient other = RawClient::tcp(server->tcp_port());
  command::Key wrong = test_key();
  wrong[0] ^= 1;
  other.set_key(wrong);
  ASSERT_TRUE(other.send(Type::start, 3));
  auto b = other.receive();
  ASSERT_TRUE(b.has_value());
  EXPECT_EQ(b->result.code, ResultCode::unauthenticated);
  // Unsigned on TCP.
  ASSERT_TRUE(c.send_raw(c.build(Type::status, 4, {}, false)));
  a = c.read_answer();
  EXPECT_EQ(a.code, ResultCode::unauthenticated);
  EXPECT_EQ(a.reason, "unsigned message: TCP needs an HMAC-SHA256 tag (a key)");
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
  EXPECT_GE(server->stats().unauthenticated, 3u);
}

TEST_F(ServerTest, ReplayedAndOldSequencesAreRefusedAcrossConnections) {
  LANCIO_REQUIRE_HMAC();
  config.tcp_listen = "127.0.0.1:0";
  config.key_path = key_file();
  start_server();
  const auto good = bytes_of(*sample_plan());
  std::vector<std::uint8_t> recorded;
  {
    auto c = tcp_client();
    recorded = c.build(Type::upload, 500, upload_payload(good));
    ASSERT_TRUE(c.send_raw(recorded));
    ASSERT_EQ(c.read_answer().code, ResultCode::accepted);
    ASSERT_EQ(c.request(Type::status, 501).code, ResultCode::accepted);
  }
  auto c = tcp_client();
  // The very same bytes again, on a new connection: a replay.
  ASSERT_TRUE(c.send_raw(recorded));
  auto a = c.read_answer();
  EXPECT_EQ(a.code, ResultCode::replayed);
  EXPECT_EQ(a.reason, "replayed sequence: 500 is not above the last seen 501");
  // An old sequence with a valid tag.
  auto other = sample_plan(30);
  a = c.request(Type::upload, 400, upload_payload(bytes_of(*other)));
  EXPECT_EQ(a.code, ResultCode::replayed);
  // Equal to the last one.
  a = c.request(Type::start, 501);
  EXPECT_EQ(a.code, ResultCode::replayed);
  EXPECT_EQ(active_fingerprint(), rt::plan_fingerprint(good));
  // A fresh sequence works.
  EXPECT_EQ(c.request(Type::status, 502).code, ResultCode::accepted);
}

TEST_F(ServerTest, InitialSequenceRefusesMessagesFromBeforeARestart) {
  LANCIO_REQUIRE_HMAC();
  config.tcp_listen = "127.0.0.1:0";
  config.key_path = key_file();
  config.initial_sequence = 1'000'000;
  start_server();
  auto c = tcp_client();
  EXPECT_EQ(c.request(Type::status, 999'999).code, ResultCode::replayed);
  EXPECT_EQ(c.request(Type::status, 1'000'001).code, ResultCode::accepted);
}

TEST_F(ServerTest, UnixClientMaySignWhenTheServerHasAKey) {
  LANCIO_REQUIRE_HMAC();
  config.key_path = key_file();
  start_server();
  auto c = unix_client();
  c.set_key(test_key());
  auto a = c.request(Type::status, 10);
  EXPECT_EQ(a.code, ResultCode::accepted);
  EXPECT_TRUE(a.signed_and_valid);
  EXPECT_EQ(c.request(Type::status, 10).code, ResultCode::replayed);
}

TEST_F(ServerTest, TimeoutWhenTheLoopDoesNotAnswer) {
  config.loop_timeout = std::chrono::milliseconds(100);
  start_server(false);
  auto c = unix_client();
  auto a = c.request(Type::status, 1);
  EXPECT_EQ(a.code, ResultCode::timeout);
  // Still unanswered: the next request waits its turn, then times out too, without posting.
  a = c.request(Type::start, 2);
  EXPECT_EQ(a.code, ResultCode::timeout);
  EXPECT_EQ(a.reason, "the controller has not answered an earlier request");
  // The loop comes back: the stale answer is consumed and requests flow again.
  loop = std::make_unique<FakeLoop>(*mailbox, *store);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(c.request(Type::status, 3).code, ResultCode::accepted);
}

TEST_F(ServerTest, TwoClientsTakeTurns) {
  start_server();
  auto a = unix_client(), b = unix_client();
  for (int i = 0; i < 20; ++i) {
    ASSERT_TRUE(a.send(Type::status, static_cast<std::uint64_t>(2 * i + 1)));
    ASSERT_TRUE(b.send(Type::status, static_cast<std::uint64_t>(2 * i + 2)));
    EXPECT_EQ(a.read_answer().code, ResultCode::accepted);
    EXPECT_EQ(b.read_answer().code, ResultCode::accepted);
  }
}

TEST_F(ServerTest, TelemetryStreamUntilTheClientDisconnects) {
  start_server();
  auto c = unix_client();
  const auto a = c.request(Type::subscribe, 7);
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::accepted);
  std::vector<rt::TelemetryRecord> records(5);
  for (int i = 0; i < 5; ++i) {
    records[i].tick = 100 + static_cast<std::uint64_t>(i);
    records[i].plan_step = i;
    records[i].measured_palm = {0.1, 0.5 + 0.01 * i, 0.2};
    records[i].flags = rt::telemetry_flags::palm_valid;
  }
  EXPECT_TRUE(server->publish(records));
  for (int i = 0; i < 5; ++i) {
    auto r = c.receive();
    ASSERT_TRUE(r.has_value());
    ASSERT_EQ(r->header.type, Type::telemetry);
    EXPECT_EQ(r->header.sequence, 8u + static_cast<std::uint64_t>(i));
    EXPECT_EQ(r->telemetry.tick, 100u + static_cast<std::uint64_t>(i));
    EXPECT_EQ(r->telemetry.plan_step, i);
    EXPECT_DOUBLE_EQ(r->telemetry.measured_palm[1], 0.5 + 0.01 * i);
    EXPECT_EQ(r->telemetry.flags, rt::telemetry_flags::palm_valid);
    EXPECT_EQ(r->telemetry.dropped, 0u);
  }
  // Requests still work on a subscribed connection.
  EXPECT_EQ(c.request(Type::status, 20).code, ResultCode::accepted);
  c = RawClient();  // disconnect: the server drops the subscriber
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_TRUE(server->publish(records));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(server->stats().telemetry_sent, 5u);
}

// A subscriber that asks for stream version 2 gets the correction; one that does not (an older lancio) gets
// the 248-byte records it always did.
TEST_F(ServerTest, TelemetryStreamVersionTwoCarriesTheCorrection) {
  start_server();
  auto old_client = unix_client();
  auto new_client = unix_client();
  ASSERT_EQ(old_client.request(Type::subscribe, 3).code, ResultCode::accepted);
  const std::uint8_t v2[1] = {2};
  ASSERT_EQ(new_client.request(Type::subscribe, 5, v2).code, ResultCode::accepted);
  std::vector<rt::TelemetryRecord> records(1);
  records[0].tick = 9;
  records[0].flags = rt::telemetry_flags::corrected;
  records[0].correction = {1.25, 0, 0, 0, 0, 0, -0.5};
  records[0].reference = {0.1, 0.55, 0.25};
  EXPECT_TRUE(server->publish(records));
  const auto o = old_client.receive();
  ASSERT_TRUE(o.has_value());
  ASSERT_EQ(o->header.type, Type::telemetry);
  EXPECT_EQ(o->header.payload_length, command::kTelemetryBytesV1);
  EXPECT_EQ(o->telemetry.tick, 9u);
  EXPECT_TRUE(std::isnan(o->telemetry.correction[0]));
  const auto n = new_client.receive();
  ASSERT_TRUE(n.has_value());
  ASSERT_EQ(n->header.type, Type::telemetry);
  EXPECT_EQ(n->header.payload_length, command::kTelemetryBytes);
  EXPECT_EQ(n->telemetry.correction, records[0].correction);
  EXPECT_EQ(n->telemetry.reference, records[0].reference);
  EXPECT_EQ(n->telemetry.flags, rt::telemetry_flags::corrected);
}

// ---- connections that cannot lock anyone out, and the abort path
// ----------------------------------------------

namespace lockout {

// Opens n connections that never send a byte.
std::vector<RawClient> idle(int n, const std::function<RawClient()>& connect) {
  std::vector<RawClient> v;
  for (int i = 0; i < n; ++i) v.push_back(connect());
  return v;
}

}  // namespace lockout

class ServerLockoutTest : public ServerTest {
 protected:
  void SetUp() override {
    ServerTest::SetUp();
    config.max_clients = 8;
    config.reserved_clients = 3;
  }
  void start_tcp() {
    config.tcp_listen = "127.0.0.1:0";
    config.key_path = key_file();
    start_server();
  }
};

TEST_F(ServerLockoutTest, AFloodOfIdleConnectionsLocksNobodyOut) {
  LANCIO_REQUIRE_HMAC();
  start_tcp();
  // Far more idle connections than the server takes, on both sockets (TCP ones need no key to connect).
  auto tcp_flood = lockout::idle(40, [&] { return RawClient::tcp(server->tcp_port()); });
  auto t = tcp_client();  // a client with the key gets in (it displaces a silent TCP connection)
  EXPECT_EQ(t.request(Type::status, 1).code, ResultCode::accepted);
  auto unix_flood = lockout::idle(40, [&] { return unix_client(); });
  auto u = unix_client();
  const auto a = u.request(Type::status, 2);
  EXPECT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_EQ(u.request(Type::abort, 3).code, ResultCode::accepted);
  const auto st = server->stats();
  EXPECT_GT(st.clients_evicted, 0u);
  // The flood does not displace clients that authenticated and are talking.
  auto more = lockout::idle(20, [&] { return RawClient::tcp(server->tcp_port()); });
  EXPECT_EQ(u.request(Type::status, 4).code, ResultCode::accepted);
  EXPECT_EQ(t.request(Type::status, 5).code, ResultCode::accepted);
  EXPECT_GT(server->stats().clients_refused, 0u);  // those TCP connections had nobody they may displace
}

TEST_F(ServerLockoutTest, UnauthenticatedTcpClientsNeverTakeTheReservedRoom) {
  LANCIO_REQUIRE_HMAC();
  start_tcp();
  // Five UNIX clients that talk: they hold 5 of the 8 slots; unauthenticated TCP may have 8 - 3 = 5, but the
  // room left is 3.
  std::vector<RawClient> talking;
  for (int i = 0; i < 5; ++i) {
    talking.push_back(unix_client());
    ASSERT_EQ(talking.back().request(Type::status, 10 + static_cast<std::uint64_t>(i)).code,
              ResultCode::accepted);
  }
  auto flood = lockout::idle(30, [&] { return RawClient::tcp(server->tcp_port()); });
  for (std::size_t i = 0; i < talking.size(); ++i)
    EXPECT_EQ(talking[i].request(Type::status, 20 + i).code, ResultCode::accepted) << "client " << i;
  // A new UNIX client still gets in (it displaces a silent TCP one).
  auto late = unix_client();
  EXPECT_EQ(late.request(Type::status, 30).code, ResultCode::accepted);
}

TEST_F(ServerLockoutTest, SilentAndIdleClientsAreClosed) {
  LANCIO_REQUIRE_HMAC();
  config.first_message_timeout = std::chrono::milliseconds(300);
  config.idle_timeout = std::chrono::milliseconds(600);
  start_tcp();
  auto silent_tcp = RawClient::tcp(server->tcp_port());
  auto silent_unix = unix_client();
  // An unsigned TCP message is answered, but does not count as the first (authenticated) message.
  auto unsigned_tcp = RawClient::tcp(server->tcp_port());
  ASSERT_EQ(unsigned_tcp.request(Type::status, 1).code, ResultCode::unauthenticated);
  auto talker = unix_client();
  ASSERT_EQ(talker.request(Type::status, 2).code, ResultCode::accepted);
  auto subscriber = unix_client();
  ASSERT_EQ(subscriber.request(Type::subscribe, 3).code, ResultCode::accepted);
  // The talker keeps its connection while it talks within the idle timeout (1 s: the silent ones are closed
  // meanwhile), and loses it once it stops.
  for (int i = 0; i < 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    ASSERT_EQ(talker.request(Type::status, 4 + static_cast<std::uint64_t>(i)).code, ResultCode::accepted)
        << i;
  }
  EXPECT_TRUE(silent_tcp.closed_by_peer(std::chrono::milliseconds(100)));
  EXPECT_TRUE(silent_unix.closed_by_peer(std::chrono::milliseconds(100)));
  EXPECT_TRUE(unsigned_tcp.closed_by_peer(std::chrono::milliseconds(100)));
  EXPECT_TRUE(talker.closed_by_peer(std::chrono::milliseconds(3000)));
  // A subscriber is never idle (it is being sent the stream).
  EXPECT_EQ(subscriber.request(Type::status, 10).code, ResultCode::accepted);
  EXPECT_GE(server->stats().clients_dropped, 4u);
}

TEST_F(ServerTest, AnAbortNeverWaitsBehindAnotherRequest) {
  config.loop_timeout = std::chrono::milliseconds(3000);
  start_server();
  loop->answer_requests.store(false);  // the loop is busy with an upload: it stays in the mailbox
  auto uploader = unix_client();
  ASSERT_TRUE(uploader.send(Type::upload, 1, upload_payload(bytes_of(*sample_plan()))));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  auto operator_client = unix_client();
  const auto t0 = std::chrono::steady_clock::now();
  const auto a = operator_client.request(Type::abort, 2);
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_EQ(a.code, ResultCode::accepted) << a.reason;
  EXPECT_EQ(loop->aborts.load(), 1);
  EXPECT_LT(waited, config.loop_timeout / 2) << "the abort waited behind the upload";
  // Two aborts at once: both answered.
  auto other = unix_client();
  ASSERT_TRUE(operator_client.send(Type::abort, 3));
  ASSERT_TRUE(other.send(Type::abort, 4));
  EXPECT_EQ(operator_client.read_answer().code, ResultCode::accepted);
  EXPECT_EQ(other.read_answer().code, ResultCode::accepted);
  loop->answer_requests.store(true);
  EXPECT_EQ(uploader.read_answer().code, ResultCode::accepted);
}

TEST_F(ServerTest, AnAbortTimesOutWhenTheLoopIsGone) {
  config.loop_timeout = std::chrono::milliseconds(200);
  start_server(false);
  auto c = unix_client();
  const auto a = c.request(Type::abort, 1);
  EXPECT_EQ(a.code, ResultCode::timeout);
  EXPECT_EQ(a.reason, "the controller did not act on the abort within 200 ms");
}

TEST_F(ServerTest, CountersFollowTheStatus) {
  start_server();
  auto c = unix_client();
  ASSERT_TRUE(c.send(Type::counters, 1));
  const auto a = c.read_answer();
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.code, ResultCode::accepted);
  const auto k = c.receive();
  ASSERT_TRUE(k.has_value());
  ASSERT_EQ(k->header.type, Type::counters_report);
  EXPECT_EQ(k->header.sequence, 1u);
  command::MessageView m;
  command::CommandError e;
  ASSERT_TRUE(command::parse_message(k->bytes, m, e)) << e.field << ": " << e.reason;
  command::Counters counters;
  ASSERT_TRUE(command::parse_counters(m.payload, counters, e));
  EXPECT_EQ(counters.implausible_joint, 11u);  // FakeLoop's
  EXPECT_EQ(counters.foreign_frames, 3u);
}
}  // namespace
}  // namespace lancio::test
