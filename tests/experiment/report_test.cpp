// report.md and the summaries rendered from a fabricated set of results; results.json round trip and its
// errors.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {
namespace {

ReachRun reach_run(const std::string& model, const ReachTarget& t, int steps, std::optional<double> error) {
  ReachRun r;
  r.id = model + "-" + t.name + "-" + std::to_string(steps);
  r.model = model;
  r.model_fingerprint = 0x1234;
  r.target = t;
  r.steps = steps;
  r.predicted_error_m = 0.002;
  r.predicted_final = t.xyz;
  r.planned.plan_file = "plans/" + r.id + ".lncp";
  r.executed.outcome = error ? "done" : "fault";
  if (!error) {
    r.executed.fault = "safety_zone_measured";
    r.executed.fault_reason = "palm Y 0.46 m below 0.47";
  }
  if (error) {
    // The reached point: the error along +Y (so dYZ = dXYZ).
    r.reached = Vec3{t.xyz[0], t.xyz[1] + *error, t.xyz[2]};
    r.error_m = error;
    r.error_yz_m = error;
    r.success = *error <= kToleranceM;
    r.source = "truth";
  }
  r.trajectory.predicted = {t.xyz, t.xyz};
  r.trajectory.actual = {t.xyz, std::nullopt, t.xyz};
  return r;
}

Results fabricated() {
  const auto t = thesis_targets();
  const ReachTarget custom{"MINE", {0.12, 0.60, 0.28}};
  Results r;
  r.models = {
      {"narx", "models/narx.lncm", "narx", 0x1234, "measured on 40 practice throws: mean 0.370 s, sd 0.2 ms"},
      {"lstm", "models/lstm.lncm", "lstm", 0x5678, ""}};
  r.reach_settings = {{"profile", "ideal"}, {"seed", "1"}};
  r.reach_stack = "lancio-sim and lancio-rt";
  r.reach = {reach_run("narx", t[0], 50, 0.004),        reach_run("narx", t[1], 50, 0.012),
             reach_run("narx", t[2], 50, std::nullopt), reach_run("narx", custom, 50, 0.003),
             reach_run("narx", t[0], 100, 0.006),       reach_run("lstm", t[0], 50, 0.010)};
  r.reach.back().model_fingerprint = 0x5678;
  ThrowRun th;
  th.id = "narx-T3-100";
  th.model = "narx";
  th.model_fingerprint = 0x1234;
  th.target = {"T3", {0.1141, 0.0, 0.7639}};
  th.steps = 100;
  th.leave_step = 81;
  th.release_step = 90;
  th.predicted_landing = {0.1141, 0.0, 0.75};
  th.predicted_miss_m = 0.014;
  th.executed.outcome = "done";
  th.hand_open_tick = 1044;
  th.release_step_tick = 1090;
  th.flying_tick = 1080;
  th.landed_tick = 1120;
  th.lead_ticks = 46;
  th.delay_ticks = 37;
  th.landing = Vec3{0.1141, 0.0, 0.7439};
  th.landing_error_m = 0.02;
  th.source = "ball";
  th.trajectory.predicted = {{0.1, 0.5, 0.2}};
  th.trajectory.actual = {Vec3{0.1, 0.5, 0.2}};
  th.planner = "primitive";
  th.expected_miss_m = 0.016;
  th.release_delay_s = 0.371;
  th.model_release_velocity = Vec3{0.1, 2.0, 1.5};
  th.palm_release_velocity = Vec3{0.1, 1.9, 1.5};
  th.release_velocity_error_m_s = 0.1;
  th.model_error_m = 0.012;
  th.timing_error_m = 0.009;
  th.ball_path = {Vec3{0.1, 0.6, 0.3}, Vec3{0.1141, 0.0, 0.7439}};
  th.landing_spread_m = 0.02;
  th.arm_landing_spread_m = 0.03;
  th.arm_within_5cm_share = 0.9;
  ThrowRun far = th;  // a second throw, 80 mm off: one of two within 5 cm
  far.id = "narx-T4-100";
  far.target = {"T4", {0.1141, 0.0, 0.8639}};
  far.landing_error_m = 0.08;
  far.landing_spread_m = 0.04;
  far.arm_landing_spread_m = 0.07;
  far.arm_within_5cm_share = 0.2;
  far.planned.refused = "target (0.114, 0.000, 0.864): the best throw found is expected to miss by 80 mm";
  ThrowRun stopped = th;  // a third, stopped before the release: no landing, a miss of the throws' share
  stopped.id = "narx-T5-100";
  stopped.target = {"T5", {0.1141, 0.0, 0.9639}};
  stopped.landing.reset();
  stopped.landing_error_m.reset();
  stopped.release_delay_s.reset();
  stopped.release_velocity_error_m_s.reset();
  stopped.model_error_m.reset();
  stopped.timing_error_m.reset();
  stopped.arm_landing_spread_m.reset();  // its palm was not measured through the release window
  stopped.arm_within_5cm_share.reset();
  stopped.executed.outcome = "fault";
  stopped.executed.fault = "model_deviation";
  r.throws = {th, far, stopped};
  r.throw_settings = {{"lead_s", "0.46"}};
  return r;
}

bool has(const std::string& text, const std::string& what) {
  return text.find(what) != std::string::npos;
}

TEST(Report, SuccessTableLikeTable412WithTheThesisRows) {
  const std::string md = render_report(fabricated());
  // Columns = targets 1..4 in their order (SETUP, 02, 03, MINE); ✓ at <= 9 mm, × above, F no measurement.
  EXPECT_TRUE(has(md, "| NARX | 1 | 2 | 3 | 4 | % Succ |")) << md;
  EXPECT_TRUE(has(md, "| 50 | ✓ | × | F | ✓ | 50 |")) << md;
  // The thesis's Table 4.12 cells for the thesis targets, blank for ours; its % over the targets shown.
  EXPECT_TRUE(has(md, "| 50 thesis | ✓ | ✓ | ✓ | | 100 |")) << md;
  EXPECT_TRUE(has(md, "| 100 | ✓ | | | | 100 |")) << md;
  // Where we have no run the thesis's cell is left out too (its % is over the same targets as ours).
  EXPECT_TRUE(has(md, "| 100 thesis | ✓ | | | | 100 |")) << md;
  // The LSTM model is compared with Table 4.13: SETUP at 50 steps is a × there, 10 mm is a × here.
  EXPECT_TRUE(has(md, "| LSTM | 1 | % Succ |")) << md;
  EXPECT_TRUE(has(md, "| 50 | × | 0 |")) << md;
  EXPECT_TRUE(has(md, "| 50 thesis | × | 0 |")) << md;
  EXPECT_TRUE(has(md, "laid out like Table 4.12")) << md;
  EXPECT_TRUE(has(md, "laid out like Table 4.13")) << md;
}

TEST(Report, ErrorsPerHorizonAndPerTarget) {
  const std::string md = render_report(fabricated());
  // 50 steps: 4 runs, 2 within 9 mm; errors 4, 12, 3 mm (the fault has none): median 4.0, max 12.0; planned 2
  // mm. The thesis (NARX, SETUP/02/03 at 50): 5.1, 2.4, 4.2 mm -> median 4.2, max 5.1.
  EXPECT_TRUE(has(md, "| 50 | 4 | 2 | 50 | 4.0 | 12.0 | – | 2.0 | 4.2 | 5.1 |")) << md;
  EXPECT_TRUE(has(md, "| 100 | 1 | 1 | 100 | 6.0 | 6.0 | – | 2.0 | 5.6 | 5.6 |")) << md;
  // Per target like Table 4.2: the target row, ours, the thesis's.
  EXPECT_TRUE(has(md, "**1: SETUP**")) << md;
  EXPECT_TRUE(has(md, "| TARGET | | 0.1141 | 0.5582 | 0.2639 | 0.0000 | 0.0000 |")) << md;
  EXPECT_TRUE(has(md, "| NARX | 50 | 0.1141 | 0.5622 | 0.2639 | 0.0040 | 0.0040 | 2.0 | – | truth | done |"))
      << md;
  EXPECT_TRUE(has(md, "| NARX thesis | 50 | 0.1183 | 0.5562 | 0.2619 | 0.0051 | 0.0028 |")) << md;
  EXPECT_TRUE(has(md, "| NARX thesis | 100 | 0.1165 | 0.5530 | 0.2597 | 0.0056 | 0.0054 |")) << md;
  EXPECT_TRUE(has(md, "[palm](plots/narx-SETUP-50-palm.svg) [diff](plots/narx-SETUP-50-diff.svg)")) << md;
  // The faulted run: no point, the fault named.
  EXPECT_TRUE(has(md, "| NARX | 50 | – | – | – | – | – | 2.0 | – | – | fault: safety_zone_measured |")) << md;
  EXPECT_TRUE(has(md, "lancio-rt fault safety_zone_measured: palm Y 0.46 m below 0.47")) << md;
  // Our own target has no thesis row.
  EXPECT_TRUE(has(md, "**4: MINE**")) << md;
  const auto mine = md.find("**4: MINE**");
  const auto next = md.find("### lstm", mine);
  EXPECT_FALSE(md.substr(mine, next - mine).find("thesis |") != std::string::npos)
      << md.substr(mine, next - mine);
}

TEST(Report, ThrowTable) {
  const std::string md = render_report(fabricated());
  EXPECT_TRUE(has(md, "## Throw")) << md;
  EXPECT_TRUE(has(md,
                  "| T3 | (0.1141, 0.0000, 0.7639) | (0.1141, 0.0000, 0.7439) | 20.0 | (0.1141, 0.0000, "
                  "0.7500) | 16.0 | 46 | "
                  "0.371 | 0.10, 2.00, 1.50 | 0.10, 1.90, 1.50 | 12.0 | 9.0 | done |"))
      << md;
  EXPECT_TRUE(has(
      md,
      "Landing error over 2 landings of 3 throws: median 50.0 mm, p90 80.0 mm, max 80.0 mm; within 5 cm: 1 "
      "(50 % of the landings, 33 % of the throws; 1 of the 2 throws the planner expected within its "
      "tolerance, 50 %)"))
      << md;
  EXPECT_TRUE(has(md, "the arm's measured motions would have put 1.1 of 2 throws within 5 cm")) << md;
  EXPECT_TRUE(has(md, "- T4: the planner would have refused it: target (0.114")) << md;
  EXPECT_TRUE(has(md, "lancio-rt fault model_deviation")) << md;
}

TEST(Report, SummaryJson) {
  const auto r = fabricated();
  const auto j = nlohmann::json::parse(summary_json(r, "reach"));
  EXPECT_EQ(j["task"], "reach");
  ASSERT_EQ(j["models"].size(), 2u);
  const auto& narx = j["models"][0];
  EXPECT_EQ(narx["model"], "narx");
  ASSERT_EQ(narx["horizons"].size(), 2u);
  EXPECT_EQ(narx["horizons"][0]["steps"], 50);
  EXPECT_EQ(narx["horizons"][0]["runs"], 4);
  EXPECT_EQ(narx["horizons"][0]["successes"], 2);
  EXPECT_DOUBLE_EQ(narx["horizons"][0]["success_rate"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(narx["horizons"][0]["median_error_m"].get<double>(), 0.004);
  EXPECT_DOUBLE_EQ(narx["horizons"][0]["max_error_m"].get<double>(), 0.012);
  const auto t = nlohmann::json::parse(summary_json(r, "throw"));
  ASSERT_EQ(t["models"].size(), 1u);
  EXPECT_DOUBLE_EQ(t["models"][0]["targets"][0]["landing_error_m"].get<double>(), 0.02);
  EXPECT_EQ(t["models"][0]["targets"][0]["lead_ticks"], 46);
  EXPECT_EQ(t["models"][0]["landings"], 2);
  EXPECT_EQ(t["models"][0]["within_5cm"], 1);
  EXPECT_DOUBLE_EQ(t["models"][0]["within_5cm_share"].get<double>(), 0.5) << "of the landings";
  EXPECT_EQ(t["models"][0]["throws"], 3);
  EXPECT_DOUBLE_EQ(t["models"][0]["within_5cm_of_throws_share"].get<double>(), 1.0 / 3.0)
      << "a throw stopped before it landed counts as a miss";
  EXPECT_EQ(t["models"][0]["accepted_throws"], 2) << "the far throw's plan was refused without force";
  EXPECT_DOUBLE_EQ(t["models"][0]["within_5cm_of_accepted_share"].get<double>(), 0.5)
      << "the stopped throw is one of the accepted throws and a miss";
  EXPECT_TRUE(t["models"][0]["targets"][2]["landing_error_m"].is_null());
  EXPECT_EQ(t["models"][0]["arm_measured_throws"], 2) << "the stopped throw has no measured release window";
  EXPECT_DOUBLE_EQ(t["models"][0]["arm_within_5cm_expected"].get<double>(), 1.1);
  EXPECT_DOUBLE_EQ(t["models"][0]["median_arm_landing_spread_m"].get<double>(), 0.05);
  EXPECT_DOUBLE_EQ(t["models"][0]["median_planned_landing_spread_m"].get<double>(), 0.03);
  EXPECT_DOUBLE_EQ(t["models"][0]["targets"][1]["arm_within_5cm_share"].get<double>(), 0.2);
  const std::string throw_text = summary_text(r, "throw");
  EXPECT_TRUE(has(throw_text,
                  "would have put 1.1 of 2 throws within 5 cm (landing spread over "
                  "the delay: median 50.0 mm measured, 30.0 mm planned)"))
      << throw_text;
  EXPECT_DOUBLE_EQ(t["models"][0]["p90_landing_error_m"].get<double>(), 0.08);
  EXPECT_DOUBLE_EQ(t["models"][0]["targets"][0]["model_error_m"].get<double>(), 0.012);
  EXPECT_TRUE(has(throw_text,
                  "within 5 cm 1 (33 % of the throws); of the 2 the planner expected within its tolerance, 1 "
                  "(50 %)"))
      << throw_text;
  const std::string text = summary_text(r, "reach");
  EXPECT_TRUE(has(text, "narx")) << text;
  EXPECT_TRUE(has(text, "2 (50 %)")) << text;
}

TEST(Results, JsonRoundTrip) {
  const Results r = fabricated();
  const std::string text = to_json(r);
  const Results back = results_from_json(text, "results.json");
  EXPECT_EQ(to_json(back), text);
  ASSERT_EQ(back.reach.size(), r.reach.size());
  EXPECT_EQ(back.reach[2].executed.fault, "safety_zone_measured");
  EXPECT_FALSE(back.reach[2].error_m);
  EXPECT_EQ(back.reach[0].trajectory.actual.size(), 3u);
  EXPECT_FALSE(back.reach[0].trajectory.actual[1]);
  EXPECT_EQ(back.throws[0].lead_ticks, 46);
  EXPECT_EQ(back.models[1].fingerprint, 0x5678u);
  // The release delay a model planned with: kept; a model without one (and results before it) has none.
  EXPECT_EQ(back.models[0].release_delay, r.models[0].release_delay);
  EXPECT_EQ(back.models[1].release_delay, "");
  EXPECT_FALSE(nlohmann::json::parse(text)["models"][1].contains("release_delay"));
  EXPECT_EQ(back.reach_settings.at("profile"), "ideal");
}

TEST(Results, ErrorsNameTheField) {
  auto msg = [](const std::string& text) {
    try {
      results_from_json(text, "r.json");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  auto j = nlohmann::json::parse(to_json(fabricated()));
  j["reach"]["runs"][1].erase("error_m");
  EXPECT_EQ(msg(j.dump()), "r.json: reach.runs[1].error_m: missing");
  j = nlohmann::json::parse(to_json(fabricated()));
  j["throw"]["runs"][0]["landing"] = "here";
  EXPECT_EQ(msg(j.dump()), "r.json: throw.runs[0].landing: not [x, y, z]");
  EXPECT_NE(msg("{not json").find("r.json: not JSON"), std::string::npos);
  EXPECT_NE(msg("{}").find("not a lancio experiment results file"), std::string::npos);
}

TEST(Results, AtomicWriteReplacesTheFile) {
  const auto dir = std::filesystem::temp_directory_path() / ("experiment_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "results.json").string();
  write_file_atomic(path, "first\n");
  write_file_atomic(path, "second\n");
  std::ifstream f(path);
  std::string line;
  std::getline(f, line);
  EXPECT_EQ(line, "second");
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lancio::experiment
