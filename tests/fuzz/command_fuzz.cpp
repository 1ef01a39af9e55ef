// Fuzz target: the command message parsers (common/command.hpp) on arbitrary bytes: stream framing, whole
// messages, every payload layout, the plan and model inside an upload, key files. Invariants: never crashes
// or reads outside the input; a parsed message is rewritten byte for byte by write_message.
#include <memory>
#include <vector>

#include "fuzz_check.hpp"
#include "lancio/common/command.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"

using namespace lancio;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static auto plan = std::make_unique<plan::Plan>();
  static auto model = std::make_unique<model::Model>();
  static std::vector<std::uint8_t> buffer(command::kMaxMessageBytes);
  const std::span<const std::uint8_t> bytes(data, size);
  command::CommandError error;

  const std::size_t need = command::needed_bytes(bytes, error);
  LANCIO_FUZZ_CHECK(need == 0 || need >= command::kHeaderBytes);
  LANCIO_FUZZ_CHECK(need <= command::kMaxMessageBytes);

  command::Key key;
  (void)command::parse_key(bytes, key, error);

  // Payload parsers on the raw bytes too (they are reached with any length through a header).
  command::UploadView upload;
  command::ResultView result;
  command::StatusInfo status;
  command::TelemetrySample sample;
  (void)command::parse_upload(bytes, upload, error);
  (void)command::parse_result(bytes, result, error);
  (void)command::parse_status(bytes, status, error);
  (void)command::parse_telemetry(bytes, sample, error);

  command::MessageView m;
  if (!command::parse_message(bytes, m, error)) {
    LANCIO_FUZZ_CHECK(!error.field.empty() && !error.reason.empty());
    return 0;
  }
  LANCIO_FUZZ_CHECK(command::message_size(m.header) == size);
  LANCIO_FUZZ_CHECK(m.signing_input.size() + m.tag.size() == size);
  const std::size_t n = command::write_message(m.header, m.payload, buffer);
  LANCIO_FUZZ_CHECK(n == size);
  LANCIO_FUZZ_CHECK(std::equal(buffer.begin(),
                               buffer.begin() + static_cast<std::ptrdiff_t>(m.signing_input.size()),
                               m.signing_input.begin()));
  switch (m.header.type) {
    case command::Type::upload: {
      LANCIO_FUZZ_CHECK(command::parse_upload(m.payload, upload, error));
      plan::PlanError pe;
      (void)plan::parse(upload.plan, *plan, pe);
      model::ModelError me;
      if (upload.model_source == command::ModelSource::inline_bytes)
        (void)model::parse(upload.model, *model, me);
      break;
    }
    case command::Type::result: {
      LANCIO_FUZZ_CHECK(command::parse_result(m.payload, result, error));
      std::vector<std::uint8_t> again(4 + command::kMaxReasonBytes);
      const std::size_t r = command::write_result(result.request, result.code, result.reason, again);
      LANCIO_FUZZ_CHECK(
          r == m.payload.size() &&
          std::equal(again.begin(), again.begin() + static_cast<std::ptrdiff_t>(r), m.payload.begin()));
      break;
    }
    case command::Type::status_report: {
      LANCIO_FUZZ_CHECK(command::parse_status(m.payload, status, error));
      std::vector<std::uint8_t> again(command::kStatusBytes);
      LANCIO_FUZZ_CHECK(command::write_status(status, again) == command::kStatusBytes);
      LANCIO_FUZZ_CHECK(std::equal(again.begin(), again.end(), m.payload.begin()));
      break;
    }
    case command::Type::telemetry: {
      LANCIO_FUZZ_CHECK(command::parse_telemetry(m.payload, sample, error));
      // Both layouts parse; each writes back as the version it came in.
      const std::uint8_t version = m.payload.size() == command::kTelemetryBytesV1 ? 1 : 2;
      std::vector<std::uint8_t> again(m.payload.size());
      LANCIO_FUZZ_CHECK(command::write_telemetry(sample, again, version) == m.payload.size());
      LANCIO_FUZZ_CHECK(std::equal(again.begin(), again.end(), m.payload.begin()));
      break;
    }
    case command::Type::counters_report: {
      command::Counters counters;
      LANCIO_FUZZ_CHECK(command::parse_counters(m.payload, counters, error));
      std::vector<std::uint8_t> again(command::kCountersBytes);
      LANCIO_FUZZ_CHECK(command::write_counters(counters, again) == command::kCountersBytes);
      LANCIO_FUZZ_CHECK(std::equal(again.begin(), again.end(), m.payload.begin()));
      break;
    }
    case command::Type::subscribe: {  // an optional version byte (the telemetry layout asked for)
      std::uint8_t version = 0;
      LANCIO_FUZZ_CHECK(command::parse_subscribe(m.payload, version, error));
      LANCIO_FUZZ_CHECK(m.payload.size() <= 1 && (version == 1 || version == 2));
      break;
    }
    default:
      LANCIO_FUZZ_CHECK(m.payload.empty());
  }
  return 0;
}
