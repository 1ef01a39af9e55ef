#include "lancio/host/planio.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "lancio/common/crc32.hpp"
#include "lancio/common/quote.hpp"

namespace lancio::host {

namespace {

struct Field {
  std::string text;
  int column = 1;  // 1-based
};

std::vector<Field> split_fields(const std::string& line) {
  std::vector<Field> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    const std::size_t end = comma == std::string::npos ? line.size() : comma;
    std::size_t a = start, b = end;
    while (a < b && (line[a] == ' ' || line[a] == '\t')) ++a;
    while (b > a && (line[b - 1] == ' ' || line[b - 1] == '\t')) --b;
    out.push_back({line.substr(a, b - a), static_cast<int>(a) + 1});
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

bool to_double(const std::string& s, double& v) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = s.data() + s.size();
  if (*b == '+') ++b;
  const auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e;
}

const char* kColumnNames[] = {"step", "c0", "c1", "c2", "c3", "c4", "c5", "c6", "px", "py", "pz"};

std::string where(const std::string& name, int line, int column) {
  return name + ":" + std::to_string(line) + ":" + std::to_string(column) + ": ";
}

std::string plan_error_text(const plan::PlanError& e) {
  std::string s(e.field);
  if (e.index >= 0) s += "[" + std::to_string(e.index) + "]";
  if (e.joint >= 0) s += "[" + std::to_string(e.joint) + "]";
  return s + ": " + std::string(e.reason);
}

nlohmann::json vec3(const std::array<double, 3>& v) {
  return nlohmann::json::array({v[0], v[1], v[2]});
}

}  // namespace

std::string hex64(std::uint64_t v) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

std::uint64_t plan_fingerprint(std::span<const std::uint8_t> bytes) {
  return model::fingerprint(bytes);
}

robot::PerArmJoint<plan::JointMode> parse_modes(const std::string& text) {
  robot::PerArmJoint<plan::JointMode> modes{};
  const auto fields = split_fields(text);
  if (fields.size() != robot::kArmJoints)
    throw ImportError("--modes: expected 7 comma-separated modes (v or t), got " +
                      std::to_string(fields.size()));
  for (std::size_t j = 0; j < fields.size(); ++j) {
    const auto& f = fields[j].text;
    if (f == "v" || f == "velocity") {
      modes[j] = plan::JointMode::velocity;
    } else if (f == "t" || f == "torque") {
      modes[j] = plan::JointMode::torque;
    } else {
      throw ImportError("--modes: joint " + std::to_string(j) + ": " + quote_user_text(f) +
                        " is not v (velocity) or t (torque)");
    }
  }
  return modes;
}

std::array<double, 3> parse_vector3(const std::string& text, const std::string& what) {
  const auto fields = split_fields(text);
  std::array<double, 3> v{};
  if (fields.size() != 3) throw ImportError(what + ": expected x,y,z");
  for (int a = 0; a < 3; ++a)
    if (!to_double(fields[a].text, v[a]) || !std::isfinite(v[a]))
      throw ImportError(what + ": " + quote_user_text(fields[a].text) + " is not a finite number");
  return v;
}

plan::Correction parse_correction(const std::string& text) {
  if (text == "auto") return plan::Correction::automatic;
  if (text == "on") return plan::Correction::on;
  if (text == "off") return plan::Correction::off;
  throw ImportError("--correction: " + quote_user_text(text) + " is not auto, on or off");
}

std::unique_ptr<plan::Plan> import_csv(const std::string& text, const std::string& name,
                                       const ImportOptions& options) {
  auto p = std::make_unique<plan::Plan>();
  p->modes = options.modes;
  std::size_t columns = 0;
  bool seen_data = false, seen_anything = false;
  int line_no = 0;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    const auto fields = split_fields(line);
    double probe;
    if (!seen_anything && !to_double(fields[0].text, probe)) {  // header row
      seen_anything = true;
      if (fields.size() != 8 && fields.size() != 11)
        throw ImportError(where(name, line_no, 1) + "header has " + std::to_string(fields.size()) +
                          " columns; expected step,c0..c6 (8) or step,c0..c6,px,py,pz (11)");
      continue;
    }
    seen_anything = true;
    if (fields.size() != 8 && fields.size() != 11)
      throw ImportError(where(name, line_no, 1) + std::to_string(fields.size()) +
                        " fields; expected step,c0..c6 (8) or step,c0..c6,px,py,pz (11)");
    if (!seen_data) columns = fields.size();
    if (fields.size() != columns)
      throw ImportError(where(name, line_no, 1) + std::to_string(fields.size()) +
                        " fields, but the first row had " + std::to_string(columns));
    seen_data = true;
    const int k = p->steps;
    if (k >= plan::kMaxSteps) throw ImportError(where(name, line_no, 1) + "more than 1000 steps");
    std::array<double, 11> v{};
    for (std::size_t i = 0; i < fields.size(); ++i) {
      if (!to_double(fields[i].text, v[i]))
        throw ImportError(where(name, line_no, fields[i].column) + kColumnNames[i] + ": " +
                          quote_user_text(fields[i].text) + " is not a number");
      if (!std::isfinite(v[i]))
        throw ImportError(where(name, line_no, fields[i].column) + kColumnNames[i] + ": is not finite");
    }
    if (v[0] != static_cast<double>(k))
      throw ImportError(where(name, line_no, fields[0].column) + "step: expected " + std::to_string(k) +
                        ", got " + quote_user_text(fields[0].text) + " (steps count 0, 1, 2, ... in order)");
    for (int j = 0; j < robot::kArmJoints; ++j) p->commands[k][j] = v[1 + j];
    p->predicted_palm[k] = columns == 11 ? std::array<double, 3>{v[8], v[9], v[10]} : kSetupPalm;
    p->steps = static_cast<std::uint16_t>(k + 1);
  }
  if (p->steps == 0) throw ImportError(name + ": no steps (expected rows step,c0..c6[,px,py,pz])");
  if (!(options.dt_s > 0) || options.dt_s > 1.0) throw ImportError("--dt: must be in (0, 1] s");
  p->dt_us = static_cast<std::uint32_t>(std::llround(options.dt_s * 1e6));
  if (p->dt_us == 0) throw ImportError("--dt: below 1 us");
  if (!(options.lead_s >= 0) || options.lead_s > 10.0) throw ImportError("--lead: must be in [0, 10] s");
  p->hand_open_lead_us = static_cast<std::uint32_t>(std::llround(options.lead_s * 1e6));
  if (options.release_step >= 0 && options.release_step >= p->steps)
    throw ImportError("--release-step " + std::to_string(options.release_step) + ": the plan has " +
                      std::to_string(p->steps) + " steps (0.." + std::to_string(p->steps - 1) + ")");
  p->release_step = options.release_step < 0 ? -1 : options.release_step;
  if (options.correction == plan::Correction::on && columns != 11)
    throw ImportError("--correction on: " + name +
                      " has no px,py,pz columns: the correction follows the predicted palm");
  p->correction = options.correction;
  p->target = options.target ? *options.target : p->predicted_palm[p->steps - 1];
  p->model_fingerprint = 0;
  // Check it exactly as lancio-rt will parse it.
  const auto bytes = serialize_plan(*p);
  auto back = std::make_unique<plan::Plan>();
  plan::PlanError e;
  if (!plan::parse(bytes, *back, e)) {
    if (std::string_view(e.field) == "hand_open_lead_us")
      throw ImportError("--release-step " + std::to_string(p->release_step) + " with --lead " +
                        std::to_string(options.lead_s) + " s opens the hand before the plan starts");
    throw ImportError(name + ": the plan would be refused: " + plan_error_text(e));
  }
  return p;
}

std::vector<std::uint8_t> read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot open: " + std::strerror(errno));
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (f.bad()) throw std::runtime_error(path + ": read error");
  return bytes;
}

void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw std::runtime_error(path + ": cannot open for writing: " + std::strerror(errno));
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) throw std::runtime_error(path + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": cannot rename into place: " + std::strerror(e));
  }
}

std::vector<std::uint8_t> serialize_plan(const plan::Plan& plan) {
  std::vector<std::uint8_t> bytes(plan::serialized_size(plan));
  if (plan::serialize(plan, bytes) != bytes.size()) throw std::runtime_error("plan does not serialize");
  return bytes;
}

nlohmann::json plan_json(const plan::Plan& p, bool full) {
  nlohmann::json j;
  j["kind"] = "plan";
  j["version"] = p.format_version();
  j["steps"] = p.steps;
  j["dt_s"] = p.dt_us / 1e6;
  j["duration_s"] = p.steps * p.dt_us / 1e6;
  nlohmann::json modes = nlohmann::json::array();
  for (auto m : p.modes) modes.push_back(m == plan::JointMode::torque ? "torque" : "velocity");
  j["modes"] = modes;
  j["release_step"] = p.has_release() ? nlohmann::json(p.release_step) : nlohmann::json(nullptr);
  j["hand_open_lead_s"] = p.hand_open_lead_us / 1e6;
  j["hand_open_step"] =
      p.has_release()
          ? nlohmann::json(p.release_step - std::llround(static_cast<double>(p.hand_open_lead_us) / p.dt_us))
          : nlohmann::json(nullptr);
  j["model_fingerprint"] =
      p.model_fingerprint ? nlohmann::json(hex64(p.model_fingerprint)) : nlohmann::json(nullptr);
  j["correction"] = p.correction == plan::Correction::on    ? "on"
                    : p.correction == plan::Correction::off ? "off"
                                                            : "auto";
  j["may_correct"] = p.may_correct();
  j["target"] = vec3(p.target);
  robot::PerArmJoint<double> max_abs{};
  std::array<double, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (int k = 0; k < p.steps; ++k) {
    for (int jj = 0; jj < robot::kArmJoints; ++jj)
      max_abs[jj] = std::max(max_abs[jj], std::fabs(p.commands[k][jj]));
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], p.predicted_palm[k][a]);
      hi[a] = std::max(hi[a], p.predicted_palm[k][a]);
    }
  }
  j["command_max_abs"] = max_abs;
  if (p.steps > 0) {
    j["predicted_palm"] = {{"first", vec3(p.predicted_palm[0])},
                           {"last", vec3(p.predicted_palm[p.steps - 1])},
                           {"min", vec3(lo)},
                           {"max", vec3(hi)}};
    const auto& last = p.predicted_palm[p.steps - 1];
    j["predicted_final_error_m"] =
        std::hypot(last[0] - p.target[0], last[1] - p.target[1], last[2] - p.target[2]);
  }
  if (full) {
    nlohmann::json cmds = nlohmann::json::array(), palm = nlohmann::json::array();
    for (int k = 0; k < p.steps; ++k) {
      cmds.push_back(p.commands[k]);
      palm.push_back(p.predicted_palm[k]);
    }
    j["commands"] = cmds;
    j["predicted_palm_steps"] = palm;
  }
  return j;
}

nlohmann::json model_json(const model::Model& m, bool full) {
  nlohmann::json j;
  j["kind"] = "model";
  j["version"] = model::kVersion;
  j["model_kind"] = m.kind == model::Kind::lstm ? "lstm" : "narx";
  j["inputs"] = model::kInputs;
  j["outputs"] = model::kOutputs;
  j["hidden"] = m.hidden;
  j["output_delays"] = m.output_delays;
  j["input_delays"] = m.input_delays;
  j["dt_s"] = m.dt_us / 1e6;
  j["weight_count"] = m.weight_count();
  j["fingerprint"] = hex64(model::fingerprint(m));
  j["input_norm"] = {{"offset", m.input_norm.offset}, {"scale", m.input_norm.scale}};
  j["output_norm"] = {{"offset", m.output_norm.offset}, {"scale", m.output_norm.scale}};
  if (full)
    j["weights"] = std::vector<double>(m.weights.begin(),
                                       m.weights.begin() + static_cast<std::ptrdiff_t>(m.weight_count()));
  return j;
}

nlohmann::json inspect_bytes(const std::vector<std::uint8_t>& bytes, const std::string& name, bool full) {
  auto magic_is = [&](const std::array<char, 4>& magic) {
    return bytes.size() >= 4 && std::memcmp(bytes.data(), magic.data(), 4) == 0;
  };
  nlohmann::json j;
  if (magic_is(plan::kMagic)) {
    auto p = std::make_unique<plan::Plan>();
    plan::PlanError e;
    if (!plan::parse(bytes, *p, e))
      throw std::runtime_error(name + ": not a valid plan: " + plan_error_text(e));
    j = plan_json(*p, full);
    j["fingerprint"] = hex64(plan_fingerprint(bytes));
  } else if (magic_is(model::kMagic)) {
    auto m = std::make_unique<model::Model>();
    model::ModelError e;
    std::span<const std::uint8_t> attachment;
    if (!model::parse(bytes, *m, e, &attachment)) {
      std::string field(e.field);
      if (e.index >= 0) field += "[" + std::to_string(e.index) + "]";
      throw std::runtime_error(name + ": not a valid model: " + field + ": " + std::string(e.reason));
    }
    j = model_json(*m, full);
    // The model's, not the file's: an attachment (a throw calibration, an envelope) is not part of it.
    j["fingerprint"] = hex64(model::fingerprint(*m));
    j["attachment_bytes"] = attachment.size();
  } else {
    throw std::runtime_error(name + ": not a lancio plan (LNCP) or model (LNCM) file");
  }
  j["file"] = name;
  j["size_bytes"] = bytes.size();
  j["crc32"] = hex64(crc32(std::span<const std::uint8_t>(bytes).first(bytes.size() - 4))).substr(8);
  return j;
}

}  // namespace lancio::host
