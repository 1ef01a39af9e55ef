// Model files with their attachment, and the starting point of a throw plan (planner.hpp).
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "costs.hpp"
#include "lancio/host/planio.hpp"

namespace lancio::planner {

ModelFile read_model_file(const std::string& path) {
  ModelFile f;
  try {
    f.bytes = host::read_file(path);
  } catch (const std::exception& e) {
    throw PlanRefused(fmt::format("{}: {}", path, e.what()));
  }
  f.model = std::make_unique<model::Model>();
  model::ModelError e;
  std::span<const std::uint8_t> att;
  if (!model::parse(f.bytes, *f.model, e, &att))
    throw PlanRefused(fmt::format("{}: not a model file: {}: {}", path, e.field, e.reason));
  f.attachment.assign(att.begin(), att.end());
  if (!f.attachment.empty()) {
    try {
      const auto j = nlohmann::json::parse(f.attachment);
      if (j.contains("throw_calibration"))
        f.calibration = throwing::calibration_from_json(j.at("throw_calibration").dump());
      if (j.contains("throw_families"))
        for (const auto& fam : j.at("throw_families"))
          f.families.push_back(throwing::family_from_json(fam.dump()));
      if (j.contains("throw_release_delay"))
        f.release_delay = throwing::release_delay_from_json(j.at("throw_release_delay").dump());
      if (j.contains("throw_envelope"))
        f.envelope =
            throwing::envelope_from_json(j.at("throw_envelope").dump(), path + " (its throw_envelope)");
    } catch (const nlohmann::json::exception& ex) {
      throw PlanRefused(fmt::format("{}: its attachment is not JSON: {}", path, ex.what()));
    } catch (const std::invalid_argument& ex) {
      throw PlanRefused(fmt::format("{}: {}", path, ex.what()));
    }
  }
  return f;
}

std::string attachment_with_calibration(const std::string& attachment, const throwing::Calibration& c) {
  nlohmann::json j = attachment.empty() ? nlohmann::json::object() : nlohmann::json::parse(attachment);
  j["throw_calibration"] = nlohmann::json::parse(throwing::to_json(c));
  return j.dump();
}

std::string attachment_with_families(const std::string& attachment,
                                     const std::vector<throwing::ThrowFamily>& f) {
  nlohmann::json j = attachment.empty() ? nlohmann::json::object() : nlohmann::json::parse(attachment);
  j["throw_families"] = nlohmann::json::array();
  for (const auto& one : f) j["throw_families"].push_back(nlohmann::json::parse(throwing::to_json(one)));
  return j.dump();
}

std::string attachment_with_release_delay(const std::string& attachment,
                                          const std::optional<throwing::MeasuredReleaseDelay>& d) {
  if (attachment.empty() && !d) return attachment;
  nlohmann::json j = attachment.empty() ? nlohmann::json::object() : nlohmann::json::parse(attachment);
  if (d)
    j["throw_release_delay"] = nlohmann::json::parse(throwing::to_json(*d));
  else
    j.erase("throw_release_delay");
  return j.dump();
}

Limits with_release_delay(Limits limits, const std::optional<throwing::MeasuredReleaseDelay>& measured,
                          std::string* where_from) {
  if (measured) limits.release_delay = measured->delay;
  if (where_from)
    *where_from = measured ? fmt::format("measured on {} practice throws: {}", measured->throws,
                                         throwing::describe(measured->delay))
                           : "the configuration's: " + throwing::describe(limits.release_delay);
  return limits;
}

std::string attachment_with_envelope(const std::string& attachment, const throwing::EnvelopeFile& e) {
  nlohmann::json j = attachment.empty() ? nlohmann::json::object() : nlohmann::json::parse(attachment);
  throwing::EnvelopeFile kept = e;
  std::erase_if(kept.throws, [](const throwing::EnvelopeThrow& t) { return !t.landed; });
  throwing::Vec2 c{0, 0};
  for (const auto& p : kept.envelope.boundary) c[0] += p[0], c[1] += p[1];
  if (!kept.envelope.boundary.empty())
    c[0] /= static_cast<double>(kept.envelope.boundary.size()),
        c[1] /= static_cast<double>(kept.envelope.boundary.size());
  std::sort(kept.throws.begin(), kept.throws.end(), [&](const auto& a, const auto& b) {
    return std::hypot(a.landing[0] - c[0], a.landing[2] - c[1]) <
           std::hypot(b.landing[0] - c[0], b.landing[2] - c[1]);
  });
  for (;;) {
    j["throw_envelope"] = nlohmann::json::parse(throwing::to_json(kept));
    const std::string text = j.dump();
    if (text.size() + 64 <= model::kMaxAttachmentBytes || kept.throws.empty()) return text;
    kept.throws.resize(kept.throws.size() * 3 / 4);
  }
}

void write_model_file(const std::string& path, const model::Model& m, const std::string& attachment) {
  const std::span<const std::uint8_t> att(reinterpret_cast<const std::uint8_t*>(attachment.data()),
                                          attachment.size());
  std::vector<std::uint8_t> bytes(model::serialized_size(m, att));
  if (bytes.empty() || model::serialize(m, bytes, att) != bytes.size())
    throw std::runtime_error(
        fmt::format("{}: the model or its attachment ({} bytes, at most {}) cannot be written", path,
                    attachment.size(), model::kMaxAttachmentBytes));
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error(fmt::format("cannot write {}: {}", tmp, std::strerror(errno)));
  const ssize_t w = ::write(fd, bytes.data(), bytes.size());
  const bool ok = w == static_cast<ssize_t>(bytes.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok || std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
}

PrimitiveThrowOptions primitive_throw_options(ForwardModel& model, const Vec3& target, const Limits& limits,
                                              const throwing::EnvelopeFile* envelope,
                                              const throwing::Calibration* calibration,
                                              const ThrowGuessOptions& g, std::string* source,
                                              const std::vector<throwing::ThrowFamily>* families) {
  PrimitiveThrowOptions o;
  o.target = target;
  o.limits = limits;
  o.delay = limits.release_delay;
  o.max_burst_deg_s = limits.max_command;
  o.calibration = g.calibrate && calibration != nullptr && !calibration->empty() ? calibration : nullptr;
  const throwing::ThrowFamily* family =
      families != nullptr ? throwing::nearest_family(*families, target) : nullptr;
  o.envelope = envelope != nullptr ? &envelope->envelope : nullptr;
  std::string from;
  const throwing::EnvelopeThrow* near =
      envelope != nullptr ? envelope->nearest({target[0], target[2]}) : nullptr;
  if (family != nullptr) {
    o.initial = family->base;
    o.plan_runup = family->runup;
    // The base's hand-open step, or a few either side (the family's hand_open_search).
    o.fixed_hand_open = family->hand_open_search == 0;
    o.hand_open_search = family->hand_open_search;
    o.joints = family->joints;
    o.regularisation = family->regularisation;
    o.limits.zone_margin_m = std::max(o.limits.zone_margin_m, family->zone_margin_m);
    o.calibration =
        g.calibrate && family->calibration && !family->calibration->empty() ? &*family->calibration : nullptr;
    o.path_residual = g.calibrate && family->path_residual ? &*family->path_residual : nullptr;
    from = fmt::format(
        "the model's throw family {} of {} (its base planned for ({:.3f}, {:.3f}, {:.3f}), {:.0f} mm from "
        "the "
        "target; {}{})",
        family - families->data() + 1, families->size(), family->centre[0], family->centre[1],
        family->centre[2], 1e3 * std::hypot(family->centre[0] - target[0], family->centre[2] - target[2]),
        family->calibration ? "its calibration of " + std::to_string(family->calibration->throws) + " throws"
                            : "no calibration",
        family->path_residual ? fmt::format(", its path residual of {} throws", family->path_residual->throws)
                              : std::string());
  } else if (near != nullptr) {
    o.initial = near->primitive;
    from = fmt::format("the envelope's throw {} (landed {:.0f} mm from the target)", near->id,
                       1e3 * std::hypot(near->landing[0] - target[0], near->landing[2] - target[2]));
  } else {
    throwing::PrimitiveFamily fam;
    fam.setup_deg = limits.setup_deg;
    fam.soft_min_deg = limits.soft_min_deg;
    fam.soft_max_deg = limits.soft_max_deg;
    fam.max_velocity_deg_s = limits.max_command;
    fam.release_share = 1.0;
    fam.release_delay_mean_s = limits.release_delay.mean_s;
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < g.candidates; ++i) {
      const throwing::Primitive p =
          throwing::random_primitive(fam, g.seed * 1000003ull + static_cast<std::uint64_t>(i));
      const RowMatrix Y = model.predict(p.commands());
      const double t = p.hand_open_step * kDt + limits.release_delay.mean_s;
      const throwing::PalmAt s = throwing::palm_at(Y, limits.setup_palm, t, kDt);
      const throwing::Landing l = throwing::land(s.p, s.v, target[1]);
      double miss = std::hypot(l.point[0] - target[0], l.point[2] - target[2]);
      for (Eigen::Index k = 0; k < Y.rows(); ++k)  // the zone: a guess outside it is no start
        if (Y(k, 1) < limits.zone_y_min || Y(k, 1) > limits.zone_y_max) miss += 10.0;
      if (miss < best) best = miss, o.initial = p;
    }
    from = fmt::format(
        "the best of {} random primitives through the model (predicted {:.0f} mm from the target)",
        g.candidates, best * 1e3);
  }
  while (o.initial.shapes() < g.min_shapes) o.initial.burst.push_back(throwing::Vec7{});
  if (source) *source = from;
  return o;
}

PrimitiveThrowResult plan_throw_from_families(ForwardModel& model, const Vec3& target, const Limits& limits,
                                              const throwing::EnvelopeFile* envelope,
                                              const throwing::Calibration* calibration,
                                              const ThrowGuessOptions& guess,
                                              const std::vector<throwing::ThrowFamily>& families,
                                              const std::function<void(PrimitiveThrowOptions&)>& adjust,
                                              std::string* source, PrimitiveThrowOptions* options_out) {
  // primitive_throw_options plans from this one (the nearest) too.
  const throwing::ThrowFamily* nearest = throwing::nearest_family(families, target);
  PrimitiveThrowOptions o = primitive_throw_options(model, target, limits, envelope, calibration, guess,
                                                    source, families.empty() ? nullptr : &families);
  if (adjust) adjust(o);
  PrimitiveThrowResult r = plan_throw_primitive(model, o);
  r.family = nearest != nullptr ? static_cast<int>(nearest - families.data()) : -1;
  if (options_out) *options_out = o;
  return r;
}

}  // namespace lancio::planner
