// host/planio: plan import from CSV (good and bad files, with line and column), inspect JSON fields.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "lancio/common/model.hpp"
#include "lancio/host/planio.hpp"

namespace lancio::host {
namespace {

std::string csv(int steps, bool palm = false, bool header = true) {
  std::string s =
      header ? (palm ? "step,c0,c1,c2,c3,c4,c5,c6,px,py,pz\n" : "step,c0,c1,c2,c3,c4,c5,c6\n") : "";
  for (int k = 0; k < steps; ++k) {
    s += std::to_string(k);
    for (int j = 0; j < robot::kArmJoints; ++j) {
      s += ',';
      s += std::to_string(0.5 * j + 0.01 * k);
    }
    if (palm) {
      s += ",0.1,";
      s += std::to_string(0.55 + 0.001 * k);
      s += ",0.26";
    }
    s += "\n";
  }
  return s;
}

std::string import_error(const std::string& text, const ImportOptions& o = {}) {
  try {
    import_csv(text, "in.csv", o);
  } catch (const ImportError& e) {
    return e.what();
  }
  return "no error";
}

TEST(PlanImport, CommandsOnlyRecordsTheSetupPoint) {
  const auto p = import_csv(csv(100), "in.csv", {});
  EXPECT_EQ(p->steps, 100);
  EXPECT_EQ(p->dt_us, 10000u);
  EXPECT_FALSE(p->has_release());
  EXPECT_EQ(p->model_fingerprint, 0u);
  EXPECT_DOUBLE_EQ(p->commands[99][6], 3.0 + 0.99);
  for (int k : {0, 50, 99}) EXPECT_EQ(p->predicted_palm[k], kSetupPalm);
  EXPECT_EQ(p->target, kSetupPalm);
  for (auto m : p->modes) EXPECT_EQ(m, plan::JointMode::velocity);
}

TEST(PlanImport, PalmColumnsModesReleaseLeadDt) {
  ImportOptions o;
  o.modes = parse_modes("v,v,t,v,torque,velocity,t");
  o.release_step = 80;
  o.lead_s = 0.30;
  o.dt_s = 0.01;
  o.target = parse_vector3("0.3,0.6,0.9", "--target");
  const auto p = import_csv(csv(100, true, false), "in.csv", o);
  EXPECT_EQ(p->modes[2], plan::JointMode::torque);
  EXPECT_EQ(p->modes[4], plan::JointMode::torque);
  EXPECT_EQ(p->modes[5], plan::JointMode::velocity);
  EXPECT_EQ(p->release_step, 80);
  EXPECT_EQ(p->hand_open_lead_us, 300000u);
  EXPECT_NEAR(p->predicted_palm[10][1], 0.56, 1e-12);
  EXPECT_EQ(p->target[2], 0.9);
  // And it parses as lancio-rt will.
  const auto bytes = serialize_plan(*p);
  auto back = std::make_unique<plan::Plan>();
  plan::PlanError e;
  EXPECT_TRUE(plan::parse(bytes, *back, e));
}

TEST(PlanImport, CommentsBlankLinesAndCrlf) {
  std::string text =
      "# exported by a planner\r\n\r\nstep,c0,c1,c2,c3,c4,c5,c6\r\n0,1,2,3,4,5,6,7\r\n  \r\n1, 1 "
      ",2,3,4,5,6,+7\r\n";
  const auto p = import_csv(text, "in.csv", {});
  EXPECT_EQ(p->steps, 2);
  EXPECT_EQ(p->commands[1][0], 1.0);
  EXPECT_EQ(p->commands[1][6], 7.0);
}

TEST(PlanImport, BadFilesNameLineAndColumn) {
  EXPECT_EQ(import_error("step,c0,c1,c2,c3,c4,c5,c6\n0,1,2,3,4,5,6,7\n1,1,2,abc,4,5,6,7\n"),
            "in.csv:3:7: c2: 'abc' is not a number");
  EXPECT_EQ(import_error("0,1,2,3,4,5,6,7\n2,1,2,3,4,5,6,7\n"),
            "in.csv:2:1: step: expected 1, got '2' (steps count 0, 1, 2, ... in order)");
  EXPECT_EQ(import_error("0,1,2,3,4,5,6\n"),
            "in.csv:1:1: 7 fields; expected step,c0..c6 (8) or step,c0..c6,px,py,pz (11)");
  EXPECT_EQ(import_error("0,1,2,3,4,5,6,7\n1,1,2,3,4,5,6,7,0.1,0.5,0.2\n"),
            "in.csv:2:1: 11 fields, but the first row had 8");
  EXPECT_EQ(import_error("0,1,2,3,4,5,6,nan\n"), "in.csv:1:15: c6: is not finite");
  EXPECT_EQ(import_error("0,1,2,3,4,5,6,\n"), "in.csv:1:15: c6: '' is not a number");
  EXPECT_EQ(import_error("# nothing\n"), "in.csv: no steps (expected rows step,c0..c6[,px,py,pz])");
  EXPECT_EQ(import_error("a,b\n"),
            "in.csv:1:1: header has 2 columns; expected step,c0..c6 (8) or step,c0..c6,px,py,pz (11)");
  EXPECT_EQ(import_error(csv(1001)), "in.csv:1002:1: more than 1000 steps");
  // A header anywhere but first is a bad number.
  EXPECT_EQ(import_error("0,1,2,3,4,5,6,7\nstep,c0,c1,c2,c3,c4,c5,c6\n"),
            "in.csv:2:1: step: 'step' is not a number");
}

TEST(PlanImport, AHugeFieldIsNotEchoedBack) {
  const std::string huge(10u << 20, 'x');  // a 10 MB field
  const std::string e = import_error("0,1,2," + huge + ",4,5,6,7\n");
  EXPECT_LT(e.size(), 200u) << e.substr(0, 300);
  EXPECT_EQ(e,
            "in.csv:1:7: c2: 'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...' (10485760 bytes) is not a number");
  // Control bytes are shown, not written to the terminal.
  EXPECT_EQ(import_error("0,1,2,\x1b[2J,4,5,6,7\n"), "in.csv:1:7: c2: '\\x1b[2J' is not a number");
}

TEST(PlanImport, BadOptionsAreClear) {
  ImportOptions o;
  o.release_step = 100;
  EXPECT_EQ(import_error(csv(100), o), "--release-step 100: the plan has 100 steps (0..99)");
  o.release_step = 20;  // 0.46 s lead = 46 steps before step 20
  EXPECT_NE(import_error(csv(100), o).find("opens the hand before the plan starts"), std::string::npos);
  o = ImportOptions{};
  o.dt_s = 0;
  EXPECT_EQ(import_error(csv(10), o), "--dt: must be in (0, 1] s");
  EXPECT_THROW(parse_modes("v,v,v"), ImportError);
  try {
    parse_modes("v,v,x,v,v,v,v");
  } catch (const ImportError& e) {
    EXPECT_STREQ(e.what(), "--modes: joint 2: 'x' is not v (velocity) or t (torque)");
  }
  EXPECT_THROW(parse_vector3("1,2", "--target"), ImportError);
}

TEST(Inspect, PlanJsonFields) {
  ImportOptions o;
  o.release_step = 80;
  o.modes = parse_modes("t,v,v,v,v,v,v");
  const auto p = import_csv(csv(100, true), "in.csv", o);
  const auto bytes = serialize_plan(*p);
  const auto j = inspect_bytes(bytes, "p.plan");
  EXPECT_EQ(j["kind"], "plan");
  EXPECT_EQ(j["file"], "p.plan");
  EXPECT_EQ(j["version"], 1);
  EXPECT_EQ(j["steps"], 100);
  EXPECT_DOUBLE_EQ(j["dt_s"].get<double>(), 0.01);
  EXPECT_DOUBLE_EQ(j["duration_s"].get<double>(), 1.0);
  EXPECT_EQ(j["modes"][0], "torque");
  EXPECT_EQ(j["modes"][1], "velocity");
  EXPECT_EQ(j["release_step"], 80);
  EXPECT_DOUBLE_EQ(j["hand_open_lead_s"].get<double>(), 0.46);
  EXPECT_EQ(j["hand_open_step"], 34);
  EXPECT_TRUE(j["model_fingerprint"].is_null());
  EXPECT_EQ(j["size_bytes"], bytes.size());
  EXPECT_EQ(j["fingerprint"], hex64(plan_fingerprint(bytes)));
  EXPECT_EQ(j["crc32"].get<std::string>().size(), 8u);
  EXPECT_EQ(j["target"].size(), 3u);
  EXPECT_NEAR(j["predicted_palm"]["last"][1].get<double>(), 0.55 + 0.099, 1e-9);
  EXPECT_NEAR(j["command_max_abs"][6].get<double>(), 3.99, 1e-9);
  EXPECT_FALSE(j.contains("commands"));
  const auto full = inspect_bytes(bytes, "p.plan", true);
  EXPECT_EQ(full["commands"].size(), 100u);
  EXPECT_EQ(full["predicted_palm_steps"][5].size(), 3u);
}

TEST(Inspect, ModelJsonFields) {
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::lstm;
  m->hidden = 8;
  m->output_norm.scale = {0.1, 0.2, 0.3};
  std::vector<std::uint8_t> bytes(model::serialized_size(*m));
  ASSERT_EQ(model::serialize(*m, bytes), bytes.size());
  const auto j = inspect_bytes(bytes, "m.model");
  EXPECT_EQ(j["kind"], "model");
  EXPECT_EQ(j["model_kind"], "lstm");
  EXPECT_EQ(j["hidden"], 8);
  EXPECT_EQ(j["output_delays"], 0);
  EXPECT_EQ(j["inputs"], 7);
  EXPECT_EQ(j["outputs"], 3);
  EXPECT_EQ(j["weight_count"], model::lstm_layout(8).count);
  EXPECT_EQ(j["fingerprint"], hex64(model::fingerprint(*m)));
  EXPECT_DOUBLE_EQ(j["output_norm"]["scale"][2].get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(j["dt_s"].get<double>(), 0.01);
}

TEST(Inspect, AModelsFingerprintLeavesItsAttachmentOut) {
  // A calibrated model carries its calibration after the CRC; plans name the model, so inspect must report
  // the model's fingerprint, the one lancio-rt checks a plan against, not a hash of the file.
  auto m = std::make_unique<model::Model>();
  m->kind = model::Kind::lstm;
  m->hidden = 8;
  const std::string text = R"({"throw_calibration": {}})";
  const std::span<const std::uint8_t> att(reinterpret_cast<const std::uint8_t*>(text.data()), text.size());
  std::vector<std::uint8_t> bytes(model::serialized_size(*m, att));
  ASSERT_EQ(model::serialize(*m, bytes, att), bytes.size());
  const auto j = inspect_bytes(bytes, "m.model");
  EXPECT_EQ(j["fingerprint"], hex64(model::fingerprint(*m)));
  EXPECT_NE(j["fingerprint"], hex64(model::fingerprint(std::span<const std::uint8_t>(bytes))));
  EXPECT_EQ(j["attachment_bytes"], text.size());
}

TEST(Inspect, UnknownOrBrokenFilesAreNamed) {
  std::vector<std::uint8_t> junk = {'J', 'U', 'N', 'K', 0, 0, 0, 0};
  try {
    inspect_bytes(junk, "x.bin");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "x.bin: not a lancio plan (LNCP) or model (LNCM) file");
  }
  auto bytes = serialize_plan(*import_csv(csv(10), "in.csv", {}));
  bytes[70] ^= 1;
  try {
    inspect_bytes(bytes, "p.plan");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "p.plan: not a valid plan: crc: does not match the contents");
  }
}

}  // namespace
}  // namespace lancio::host
