#pragma once
// lancio::host_planio — plan and model files on the host: `lancio plan import` (a plan from per-step commands
// in a CSV, for plans made elsewhere) and `lancio inspect` (a plan or model file as JSON, detected by its
// magic). Host only: allocates, throws.
//
// CSV import. One row per plan step, in order, comma-separated; blank lines and lines starting with '#' are
// skipped; an optional header row (first field not a number) is skipped. Columns:
//   step, c0, c1, c2, c3, c4, c5, c6 [, px, py, pz]
// step counts 0, 1, 2, ...; c0..c6 are the 7 arm joints' commands for that step (deg/s for a velocity joint,
// Nm for a torque joint, see --modes); px, py, pz (optional, m, world frame) the palm position predicted at
// the end of the step. The predicted trajectory when the CSV has no px,py,pz: the plan format refuses NaN, so
// the importer records the SETUP point (robot::kSetupPalm, 0.1141, 0.5582, 0.2639 m) at every step and
// model_fingerprint 0 ("no model"). Such a plan therefore passes the controller's predicted-trajectory
// safety-zone check trivially: only the measured palm is supervised while it runs. Give px,py,pz to have the
// prediction checked (and for --correction on: lancio-rt then corrects the plan toward it when it runs with a
// model). Every row has 8 or 11 fields, all rows the same. Errors name FILE:LINE:COLUMN (1-based;
// the column is the first character of the field at fault) and the field.
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::host {

inline constexpr std::array<double, 3> kSetupPalm = robot::kSetupPalm;  // m, the description's SETUP

// A CSV or option problem; the message says where (`lancio` exits with 1 for a bad file, 2 for a bad option).
struct ImportError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct ImportOptions {
  robot::PerArmJoint<plan::JointMode> modes{};  // default: all velocity
  std::int32_t release_step = -1;               // -1: no release
  double lead_s = robot::kHandOpenLeadS;        // hand-open lead before the release step
  double dt_s = 0.01;                           // plan step
  std::optional<std::array<double, 3>> target;  // default: the last predicted palm (or SETUP)
  // Whether lancio-rt may correct the plan online (plan::Correction). automatic leaves an imported plan
  // uncorrected (no model predicted it); on needs px,py,pz (the correction follows the predicted palm).
  plan::Correction correction = plan::Correction::automatic;
  ImportOptions() { modes.fill(plan::JointMode::velocity); }
};

// "v,v,t,v,v,v,v" or "velocity,...,torque" (7 entries). Throws ImportError.
robot::PerArmJoint<plan::JointMode> parse_modes(const std::string& text);
// "auto" | "on" | "off". Throws ImportError.
plan::Correction parse_correction(const std::string& text);
// "x,y,z". Throws ImportError.
std::array<double, 3> parse_vector3(const std::string& text, const std::string& what);

// Builds a plan from CSV text (`name` is used in messages). Checks it as lancio-rt's parser will (format
// only: the controller's limits are checked at upload). Throws ImportError.
std::unique_ptr<plan::Plan> import_csv(const std::string& text, const std::string& name,
                                       const ImportOptions& options);

// Reads a whole file. Throws std::runtime_error naming it.
std::vector<std::uint8_t> read_file(const std::string& path);
// Writes a whole file (via a temporary and rename). Throws std::runtime_error naming it.
void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes);

std::vector<std::uint8_t> serialize_plan(const plan::Plan& plan);

// `lancio inspect`: a plan (LNCP) or model (LNCM) file as JSON. full = also every step / weight. Throws
// std::runtime_error naming the file and the field at fault.
nlohmann::json inspect_bytes(const std::vector<std::uint8_t>& bytes, const std::string& name,
                             bool full = false);
nlohmann::json plan_json(const plan::Plan& plan, bool full);
nlohmann::json model_json(const model::Model& model, bool full);

std::string hex64(std::uint64_t v);  // 16 lowercase hex digits
// The fingerprint lancio-rt reports for an uploaded plan (its status' plan_fingerprint): FNV-1a 64 of the
// plan file's bytes, never 0 (the same hash as model::fingerprint over bytes, and rt::plan_fingerprint).
std::uint64_t plan_fingerprint(std::span<const std::uint8_t> bytes);

}  // namespace lancio::host
