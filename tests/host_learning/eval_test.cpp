#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "lancio/common/model.hpp"
#include "lancio/host/eval.hpp"
#include "lancio/host/narx_train.hpp"
#include "synthetic.hpp"

namespace ev = lancio::eval;
namespace nx = lancio::narx;

TEST(Eval, StatsNearestRank) {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);
  const auto s = ev::stats_of(v);
  EXPECT_EQ(s.samples, 100u);
  EXPECT_DOUBLE_EQ(s.mean_mm, 50.5);
  EXPECT_DOUBLE_EQ(s.p95_mm, 95);
  EXPECT_DOUBLE_EQ(s.max_mm, 100);
}

TEST(Eval, PerfectModelHasZeroError) {
  const nx::NarxNet teacher = lancio::testing::make_teacher(6, 2, 2, 4);
  const auto trials = lancio::testing::teacher_trials(teacher, 5, 300, 1);
  const auto m = teacher.to_model_ptr();
  const auto r = ev::evaluate(*m, trials);
  EXPECT_EQ(r.kind, "narx");
  EXPECT_EQ(r.trials, 5u);
  EXPECT_EQ(r.predictions, 5u * 299);
  ASSERT_TRUE(r.one_step);
  EXPECT_LT(r.one_step->max_mm, 1e-9);
  ASSERT_EQ(r.free_run.size(), 4u);
  for (const auto& w : r.free_run) {
    EXPECT_EQ(w.pooled.max_mm, 0.0) << w.name;  // the same kernel made the data: bit-exact
    EXPECT_EQ(w.at_end.max_mm, 0.0) << w.name;
  }
  EXPECT_EQ(r.free_run[0].pooled.samples, 5u * 50);
  EXPECT_EQ(r.free_run[1].pooled.samples, 5u * 100);
  EXPECT_EQ(r.free_run[2].pooled.samples, 5u * 200);
  EXPECT_EQ(r.free_run[3].pooled.samples, 5u * 299);
  EXPECT_EQ(r.free_run[2].at_end.samples, 5u);
}

TEST(Eval, OffsetModelHasTheOffsetAsError) {
  // Without output feedback the prediction depends on the commands only, so an output offset of d shifts
  // every prediction (one step and free run) by exactly d.
  const nx::NarxNet teacher = lancio::testing::make_teacher(5, 2, 2, 6, /*output_feedback=*/false);
  const auto trials = lancio::testing::teacher_trials(teacher, 4, 250, 3);
  nx::NarxNet shifted = teacher;
  const double d[3] = {0.003, -0.004, 0.0};  // 5 mm
  const auto l = lancio::model::narx_layout(5, 2, 2);
  for (int a = 0; a < 3; ++a)
    shifted.parameters()[static_cast<Eigen::Index>(l.b2) + a] += d[a] / shifted.output_norm.scale[a];
  const auto m = shifted.to_model_ptr();
  const auto r = ev::evaluate(*m, trials);
  ASSERT_TRUE(r.one_step);
  EXPECT_NEAR(r.one_step->mean_mm, 5.0, 1e-9);
  EXPECT_NEAR(r.one_step->max_mm, 5.0, 1e-9);
  for (const auto& w : r.free_run) {
    EXPECT_NEAR(w.pooled.mean_mm, 5.0, 1e-9) << w.name;
    EXPECT_NEAR(w.pooled.p95_mm, 5.0, 1e-9) << w.name;
    EXPECT_NEAR(w.pooled.max_mm, 5.0, 1e-9) << w.name;
  }
  EXPECT_EQ(r.free_run[2].at_end.samples, 4u);  // 250 steps >= 2 s
}

TEST(Eval, PeakVelocityErrorIsTheVelocityMissAtTheFastestTick) {
  const nx::NarxNet teacher = lancio::testing::make_teacher(6, 2, 2, 4);
  auto trials = lancio::testing::teacher_trials(teacher, 4, 200, 2);
  const auto m = teacher.to_model_ptr();
  // On the teacher's own trials the kernel is bit-exact: whatever tick is fastest, no velocity error.
  const auto exact = ev::evaluate(*m, trials);
  EXPECT_EQ(exact.peak_velocity.rms_m_s, 0.0);
  EXPECT_EQ(exact.peak_velocity.max_m_s, 0.0);
  // A palm that never moves is not a throw: no trial counts.
  auto still = trials;
  for (auto& t : still)
    for (auto& st : t.steps) st.palm = t.steps[0].palm;
  EXPECT_EQ(ev::evaluate(*m, still).peak_velocity.trials, 0u);
  // The measured palm moved 1.2 m/s faster in X than the model says from step 0 on: every measured velocity
  // is off by exactly that, so whichever tick is fastest, the model misses its velocity by 1.2 m/s.
  for (auto& t : trials)
    for (std::size_t k = 0; k < t.steps.size(); ++k)
      t.steps[k].palm[0] += 1.2 * 0.01 * static_cast<double>(k);
  const auto r = ev::evaluate(*m, trials);
  EXPECT_EQ(r.peak_velocity.trials, 4u);
  EXPECT_NEAR(r.peak_velocity.rms_m_s, 1.2, 1e-9);
  EXPECT_NEAR(r.peak_velocity.median_m_s, 1.2, 1e-9);
  EXPECT_NEAR(r.peak_velocity.max_m_s, 1.2, 1e-9);
  EXPECT_GT(r.peak_velocity.speed_median_m_s, 1.0);
  const auto text = ev::to_text(r);
  EXPECT_NE(text.find("palm velocity at the peak speed"), std::string::npos) << text;
  EXPECT_NE(ev::to_json(r).find("\"peak_velocity\""), std::string::npos);
}

TEST(Eval, CliWritesJsonAndSvgPlots) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("lancio_eval_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const nx::NarxNet teacher = lancio::testing::make_teacher(4, 2, 2, 2);
  const auto trials = lancio::testing::teacher_trials(teacher, 3, 120, 4);
  lancio::dataset::write_dataset(dir / "d.lncd", {}, trials);
  const auto m = teacher.to_model_ptr();
  std::vector<std::uint8_t> bytes(lancio::model::serialized_size(*m));
  ASSERT_EQ(lancio::model::serialize(*m, bytes), bytes.size());
  std::ofstream(dir / "m.lncm", std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  std::ostringstream out, err;
  ASSERT_EQ(ev::cli_eval(dir / "m.lncm", dir / "d.lncd", true, {1, 2, 9}, dir / "plots", out, err),
            lancio::host::ExitCode::ok)
      << err.str();
  EXPECT_NE(out.str().find("\"free_run\""), std::string::npos);
  EXPECT_NE(err.str().find("no kept trial with index 9"), std::string::npos);
  std::ifstream svg(dir / "plots" / "trial_1.svg");
  std::string text((std::istreambuf_iterator<char>(svg)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.rfind("<svg", 0), 0u);
  EXPECT_NE(text.find("<polyline"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir / "plots" / "trial_2.svg"));
  EXPECT_EQ(ev::cli_eval(dir / "d.lncd", dir / "d.lncd", false, {}, {}, out, err),
            lancio::host::ExitCode::refused);  // not a model
}

// Zero usable trials is an error, not "0.000 mm"; an unreadable record is said loudly and the rest evaluated.
TEST(Eval, CliRefusesZeroTrialsAndWarnsOfSkippedRecords) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("lancio_eval_zero_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const nx::NarxNet teacher = lancio::testing::make_teacher(4, 2, 2, 2);
  const auto m = teacher.to_model_ptr();
  std::vector<std::uint8_t> bytes(lancio::model::serialized_size(*m));
  ASSERT_EQ(lancio::model::serialize(*m, bytes), bytes.size());
  std::ofstream(dir / "m.lncm", std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  lancio::dataset::write_dataset(dir / "empty.lncd", {}, {});
  std::ostringstream out, err;
  EXPECT_EQ(ev::cli_eval(dir / "m.lncm", dir / "empty.lncd", true, {}, {}, out, err),
            lancio::host::ExitCode::refused);
  EXPECT_NE(err.str().find("no readable kept trial"), std::string::npos) << err.str();
  EXPECT_EQ(out.str(), "");
  // One-step trials: no later palm to predict.
  auto short_trials = lancio::testing::teacher_trials(teacher, 2, 1, 4);
  lancio::dataset::write_dataset(dir / "short.lncd", {}, short_trials);
  std::ostringstream out2, err2;
  EXPECT_EQ(ev::cli_eval(dir / "m.lncm", dir / "short.lncd", false, {}, {}, out2, err2),
            lancio::host::ExitCode::refused);
  EXPECT_NE(err2.str().find("nothing to evaluate"), std::string::npos) << err2.str();
  // The same for training.
  std::ostringstream out3, err3;
  EXPECT_EQ(nx::cli_train((dir / "empty.lncd").string(), (dir / "t.lncm").string(), {}, false, out3, err3),
            lancio::host::ExitCode::refused);
  EXPECT_NE(err3.str().find("no readable kept trial"), std::string::npos) << err3.str();
  EXPECT_FALSE(fs::exists(dir / "t.lncm"));
  // One damaged record of three: a WARNING naming it, the other two evaluated.
  const auto trials = lancio::testing::teacher_trials(teacher, 3, 120, 4);
  lancio::dataset::write_dataset(dir / "d.lncd", {}, trials);
  {
    std::fstream f(dir / "d.lncd", std::ios::in | std::ios::out | std::ios::binary);
    const auto middle =
        static_cast<std::streamoff>(fs::file_size(dir / "d.lncd") / 2);  // inside the 2nd trial
    f.seekg(middle);
    const char c = static_cast<char>(f.get());
    f.seekp(middle);
    f.put(static_cast<char>(c ^ 0x20));
  }
  std::ostringstream out4, err4;
  ASSERT_EQ(ev::cli_eval(dir / "m.lncm", dir / "d.lncd", true, {}, {}, out4, err4),
            lancio::host::ExitCode::ok)
      << err4.str();
  EXPECT_NE(err4.str().find("WARNING"), std::string::npos) << err4.str();
  EXPECT_NE(err4.str().find("1 unreadable record"), std::string::npos) << err4.str();
  EXPECT_NE(out4.str().find("\"trials\": 2"), std::string::npos) << out4.str();
}
