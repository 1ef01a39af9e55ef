// Writes the tiny seed corpora of the fuzz targets into DIR/<target>/ (run: lancio_fuzz_seeds
// tests/fuzz/corpus). Kept small on purpose: a few valid inputs per parser; libFuzzer finds the rest.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "lancio/common/command.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/protocol.hpp"

using namespace lancio;

static void save(const std::filesystem::path& dir, const std::string& name,
                 const std::vector<std::uint8_t>& b) {
  std::filesystem::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary)
      .write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

static std::vector<std::uint8_t> plan_bytes(int steps, bool release) {
  auto p = std::make_unique<plan::Plan>();
  p->steps = static_cast<std::uint16_t>(steps);
  p->modes[1] = plan::JointMode::torque;
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j) p->commands[k][j] = 0.5 * j - k;
    p->predicted_palm[k] = robot::kSetupPalm;
  }
  p->target = {0.2, 0.6, 0.3};
  if (release) {
    p->release_step = steps - 1;
    p->hand_open_lead_us = 10000;
  }
  std::vector<std::uint8_t> b(plan::serialized_size(*p));
  plan::serialize(*p, b);
  return b;
}

static std::vector<std::uint8_t> model_bytes(model::Kind kind, int hidden) {
  auto m = std::make_unique<model::Model>();
  m->kind = kind;
  m->hidden = static_cast<std::uint16_t>(hidden);
  if (kind == model::Kind::narx) m->output_delays = 1, m->input_delays = 2;
  for (std::size_t i = 0; i < m->weight_count(); ++i) m->weights[i] = 0.125 * static_cast<double>(i % 5);
  std::vector<std::uint8_t> b(model::serialized_size(*m));
  model::serialize(*m, b);
  return b;
}

static std::vector<std::uint8_t> message(command::Type t, std::span<const std::uint8_t> payload, bool sign) {
  command::Header h;
  h.type = t;
  h.sequence = 1700000000000000000ull;
  h.payload_length = static_cast<std::uint32_t>(payload.size());
  h.flags = sign ? command::kFlagSigned : 0;
  std::vector<std::uint8_t> b(command::message_size(h));
  command::write_message(h, payload, b);
  return b;
}

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
    return 2;
  }
  const std::filesystem::path root(argv[1]);
  save(root / "plan", "two_steps", plan_bytes(2, false));
  save(root / "plan", "release", plan_bytes(3, true));
  const auto narx = model_bytes(model::Kind::narx, 2), lstm = model_bytes(model::Kind::lstm, 1);
  save(root / "model", "narx_h2", narx);
  save(root / "model", "lstm_h1", lstm);

  const auto plan = plan_bytes(1, false);
  save(root / "command", "status", message(command::Type::status, {}, false));
  save(root / "command", "start_signed", message(command::Type::start, {}, true));
  for (auto [name, source] : {std::pair{"upload", command::ModelSource::none},
                              std::pair{"upload_model", command::ModelSource::inline_bytes},
                              std::pair{"upload_ref", command::ModelSource::reference}}) {
    command::UploadView u;
    u.plan = plan;
    u.model_source = source;
    u.model = narx;
    u.model_reference = 0x1122334455667788ull;
    std::vector<std::uint8_t> p(command::upload_size(plan.size(), source, narx.size()));
    command::write_upload(u, p);
    save(root / "command", name, message(command::Type::upload, p, false));
  }
  std::vector<std::uint8_t> r(64);
  r.resize(
      command::write_result(command::Type::upload, command::ResultCode::invalid_plan, "plan crc: bad", r));
  save(root / "command", "result", message(command::Type::result, r, true));
  command::StatusInfo s;
  command::set_text(s.state_name, "ready");
  command::set_text(s.fault_name, "none");
  std::vector<std::uint8_t> sb(command::kStatusBytes);
  command::write_status(s, sb);
  save(root / "command", "status_report", message(command::Type::status_report, sb, false));
  command::TelemetrySample t;
  std::vector<std::uint8_t> tb(command::kTelemetryBytes);
  command::write_telemetry(t, tb);
  save(root / "command", "telemetry", message(command::Type::telemetry, tb, false));

  // CAN: [id lo, id hi, len, data...] for a few decodable frames.
  const can::Message msgs[] = {can::VelocityMove{},  can::PositionFrame{}, can::StatusFrame{},
                               can::PalmFrame{},     can::TickFrame{},     can::BoardInfoReply{},
                               can::SetControlMode{}};
  int i = 0;
  for (const auto& m : msgs) {
    const can::Frame f = can::encode(m);
    std::vector<std::uint8_t> b = {static_cast<std::uint8_t>(f.id), static_cast<std::uint8_t>(f.id >> 8),
                                   f.len};
    b.insert(b.end(), f.data.begin(), f.data.begin() + f.len);
    save(root / "can_decode", "frame" + std::to_string(i++), b);
  }
  return 0;
}
