// Targets: Table 4.1, the targets CSV (and its errors, with line numbers), the throw's floor targets, horizon
// lists, and the thesis's published results as the report quotes them.
#include <gtest/gtest.h>

#include <cmath>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {
namespace {

std::string error_of(std::string_view csv) {
  try {
    parse_targets_csv(csv, "t.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Targets, ThesisTable41Exact) {
  const auto t = thesis_targets();
  ASSERT_EQ(t.size(), 10u);
  const char* names[] = {"SETUP", "02", "03", "04", "05", "06", "07", "08", "09", "10"};
  for (std::size_t i = 0; i < t.size(); ++i) EXPECT_EQ(t[i].name, names[i]);
  EXPECT_EQ(t[0].xyz, (Vec3{0.1141, 0.5582, 0.2639}));
  EXPECT_EQ(t[4].xyz, (Vec3{0.1024, 0.6130, 0.2991}));
  EXPECT_EQ(t[9].xyz, (Vec3{0.1284, 0.7003, 0.2972}));
  // Table 4.1 also prints each target's distance from SETUP (AmpMoveXYZ, AmpMoveYZ): recomputing them from
  // the coordinates checks every coordinate independently (to the table's 0.1 mm rounding).
  const double amp_xyz[] = {0, 0.0147, 0.0255, 0.0320, 0.0661, 0.0798, 0.1144, 0.1238, 0.1411, 0.1466};
  const double amp_yz[] = {0, 0.0143, 0.0254, 0.0312, 0.0651, 0.0782, 0.1132, 0.1237, 0.1411, 0.1459};
  for (std::size_t i = 0; i < t.size(); ++i) {
    const auto& p = t[i].xyz;
    const auto& s = t[0].xyz;
    EXPECT_NEAR(std::hypot(p[0] - s[0], p[1] - s[1], p[2] - s[2]), amp_xyz[i], 1.1e-4) << t[i].name;
    EXPECT_NEAR(std::hypot(p[1] - s[1], p[2] - s[2]), amp_yz[i], 1.1e-4) << t[i].name;
  }
}

TEST(Targets, ThesisResultsAsPrinted) {
  const auto t = thesis_targets();
  // Table 4.2, NARX 50 and LSTM 200.
  const auto n50 = thesis_result("narx", t[0], 50);
  ASSERT_TRUE(n50);
  EXPECT_EQ(n50->reached, (Vec3{0.1183, 0.5562, 0.2619}));
  EXPECT_DOUBLE_EQ(n50->d_xyz, 0.0051);
  EXPECT_DOUBLE_EQ(n50->d_yz, 0.0028);
  EXPECT_TRUE(n50->success);
  const auto l200 = thesis_result("lstm", t[0], 200);
  ASSERT_TRUE(l200);
  EXPECT_EQ(l200->reached, (Vec3{0.1151, 0.5445, 0.2528}));
  EXPECT_FALSE(l200->success);
  // Table 4.10 prints its NARX 200 row as "NARX 100": it is the 200 row.
  const auto t09 = thesis_result("narx", t[8], 200);
  ASSERT_TRUE(t09);
  EXPECT_EQ(t09->reached, (Vec3{0.1207, 0.6780, 0.3098}));
  EXPECT_DOUBLE_EQ(t09->d_xyz, 0.0161);
  const auto t09_100 = thesis_result("narx", t[8], 100);
  ASSERT_TRUE(t09_100);
  EXPECT_EQ(t09_100->reached, (Vec3{0.1203, 0.6992, 0.3125}));
  // Table 4.11, LSTM 100.
  const auto t10 = thesis_result("lstm", t[9], 100);
  ASSERT_TRUE(t10);
  EXPECT_EQ(t10->reached, (Vec3{0.1294, 0.6882, 0.2990}));
  EXPECT_DOUBLE_EQ(t10->d_yz, 0.0122);

  // Tables 4.12 / 4.13: the % Succ column as printed.
  auto rate = [&](const char* kind, int steps) {
    int ok = 0;
    for (const auto& target : t) ok += thesis_result(kind, target, steps)->success ? 1 : 0;
    return ok * 10;
  };
  EXPECT_EQ(rate("narx", 50), 70);
  EXPECT_EQ(rate("narx", 100), 90);
  EXPECT_EQ(rate("narx", 200), 60);
  EXPECT_EQ(rate("lstm", 50), 40);
  EXPECT_EQ(rate("lstm", 100), 50);
  EXPECT_EQ(rate("lstm", 200), 10);
  // Table 4.12, 50 steps: ✓ ✓ ✓ ✓ ✓ × ✓ ✓ × ×.
  const bool narx50[] = {true, true, true, true, true, false, true, true, false, false};
  for (std::size_t i = 0; i < 10; ++i) EXPECT_EQ(thesis_result("narx", t[i], 50)->success, narx50[i]) << i;

  // Not a thesis case: another horizon, another kind, a target with the name but not the coordinates.
  EXPECT_FALSE(thesis_result("narx", t[0], 75));
  EXPECT_FALSE(thesis_result("mlp", t[0], 50));
  EXPECT_FALSE(thesis_result("narx", ReachTarget{"05", {0.1024, 0.6130, 0.3000}}, 50));
  EXPECT_EQ(thesis_number(ReachTarget{"05", {0.1024, 0.6130, 0.3000}}), 0);
  EXPECT_EQ(thesis_number(ReachTarget{"05", {0.10242, 0.6130, 0.2991}}), 5);  // within 0.05 mm
  EXPECT_EQ(thesis_number(ReachTarget{"X", t[3].xyz}), 0);
}

TEST(Targets, CsvParses) {
  const auto t = parse_targets_csv(
      "# my targets\n"
      "name,x,y,z\n"
      "\n"
      "A, 0.1, 0.55, 0.26\r\n"
      "  # an indented comment\n"
      "b_2-c.d,0.12,0.6,-0.3\n",
      "t.csv");
  ASSERT_EQ(t.size(), 2u);
  EXPECT_EQ(t[0].name, "A");
  EXPECT_EQ(t[0].xyz, (Vec3{0.1, 0.55, 0.26}));
  EXPECT_EQ(t[1].name, "b_2-c.d");
  EXPECT_EQ(t[1].xyz, (Vec3{0.12, 0.6, -0.3}));
  // No header and no trailing newline.
  const auto u = parse_targets_csv("P,1,2,3", "u.csv");
  ASSERT_EQ(u.size(), 1u);
  EXPECT_EQ(u[0].xyz, (Vec3{1, 2, 3}));
}

TEST(Targets, CsvErrorsNameFileLineAndField) {
  EXPECT_EQ(error_of("name,x,y,z\nA,0.1,0.5\n"), "t.csv:2: 3 fields, expected 4 (name,x,y,z)");
  EXPECT_EQ(error_of("# c\nA,0.1,0.5,0.2,9\n"), "t.csv:2: 5 fields, expected 4 (name,x,y,z)");
  EXPECT_EQ(error_of("A,0.1,0.5,0.2\n\nB,0.1,abc,0.2\n"), "t.csv:3: y: 'abc' is not a number");
  EXPECT_EQ(error_of("A,0.1,0.5,0.2\nB,0.1,0.5,\n"), "t.csv:2: z: '' is not a number");
  EXPECT_EQ(error_of("A,nan,0.5,0.2\n"), "t.csv:1: x: 'nan' is not finite");
  EXPECT_EQ(error_of("A,0.1,558,0.2\n"), "t.csv:1: y: 558 m is not a point near the arm (metres, not mm?)");
  EXPECT_EQ(error_of("A,0.1,0.5,0.2\nA,0.1,0.6,0.2\n"), "t.csv:2: name: 'A' appears twice");
  EXPECT_NE(error_of("A,0.1,0.5,0.2\nmy target,0.1,0.6,0.2\n")
                .find("t.csv:2: name: 'my target' is not a target name"),
            std::string::npos);
  EXPECT_EQ(error_of("# nothing\n\n"), "t.csv: no target (rows: name,x,y,z in metres)");
  // A header is only allowed on the first data line: later, a non-number is an error.
  EXPECT_EQ(error_of("A,0.1,0.5,0.2\nname,x,y,z\n"), "t.csv:2: x: 'x' is not a number");
  EXPECT_THROW(read_targets_csv("/nonexistent/targets.csv"), InputError);
}

TEST(Targets, DefaultThrowTargets) {
  const Vec3 setup{0.1141, 0.5582, 0.2639};
  const auto t = default_throw_targets(setup);
  ASSERT_EQ(t.size(), 5u);
  const double dx[] = {0.05, -0.05, 0.1, 0, 0.05};
  for (std::size_t i = 0; i < 5; ++i) {
    const char name[] = {'T', static_cast<char>('1' + i),
                         '\0'};  // (GCC 12 -Wrestrict misfires on "T" + to_string)
    EXPECT_EQ(t[i].name, name);
    EXPECT_NEAR(t[i].xyz[0], setup[0] + dx[i], 1e-12);
    EXPECT_EQ(t[i].xyz[1], 0.0);
    EXPECT_NEAR(t[i].xyz[2], setup[2] + 0.2 + 0.075 * static_cast<double>(i), 1e-12);  // 0.2 .. 0.5 m ahead
  }
}

TEST(Targets, Horizons) {
  EXPECT_EQ(parse_horizons("50,100,200"), (std::vector<int>{50, 100, 200}));
  EXPECT_EQ(parse_horizons(" 75 "), (std::vector<int>{75}));
  auto msg = [](const char* s) {
    try {
      parse_horizons(s);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_EQ(msg("50,x"), "--horizons: 'x' is not a number of steps (e.g. 50,100,200)");
  EXPECT_EQ(msg("50,,100"), "--horizons: '' is not a number of steps (e.g. 50,100,200)");
  EXPECT_EQ(msg("1"), "--horizons: 1 is outside 2..1000 steps");
  EXPECT_EQ(msg("1001"), "--horizons: 1001 is outside 2..1000 steps");
  EXPECT_EQ(msg("50,50"), "--horizons: 50 appears twice");
  EXPECT_EQ(msg(""), "--horizons: no horizon (e.g. 50,100,200)");
}

}  // namespace
}  // namespace lancio::experiment
