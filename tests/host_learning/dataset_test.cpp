#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "lancio/host/dataset.hpp"

namespace ds = lancio::dataset;
namespace robot = lancio::robot;
namespace fs = std::filesystem;

namespace {

fs::path temp_path(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("lancio_ds_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path p = dir / name;
  fs::remove(p);
  return p;
}

ds::Trial make_trial(std::uint32_t index, std::size_t steps, bool kept = true) {
  ds::Trial t;
  t.meta.index = index;
  t.meta.seed = 1000 + index;
  t.meta.sinusoids = static_cast<std::uint8_t>(1 + index % 5);
  t.meta.modes[3] = lancio::plan::JointMode::torque;
  t.meta.kept = kept;
  if (!kept) t.meta.reason = "left the safety zone (y 0.46 m)";
  for (std::size_t kk = 0; kk < steps; ++kk) {
    const double k = static_cast<double>(kk);
    ds::Step s;
    for (int j = 0; j < robot::kArmJoints; ++j) {
      s.command[j] = index * 0.5 + k * 0.1 + j;
      s.joints[j] = -static_cast<double>(k) - j * 0.25;
    }
    s.palm = {0.1 + 1e-4 * k, 0.55 + index * 1e-3, 0.26 - 1e-5 * k};
    t.steps.push_back(s);
  }
  return t;
}

void expect_same(const ds::Trial& a, const ds::Trial& b) {
  EXPECT_EQ(a.meta.index, b.meta.index);
  EXPECT_EQ(a.meta.seed, b.meta.seed);
  EXPECT_EQ(a.meta.sinusoids, b.meta.sinusoids);
  EXPECT_EQ(a.meta.modes, b.meta.modes);
  EXPECT_EQ(a.meta.kept, b.meta.kept);
  EXPECT_EQ(a.meta.reason, b.meta.reason);
  ASSERT_EQ(a.steps.size(), b.steps.size());
  for (std::size_t k = 0; k < a.steps.size(); ++k) {
    EXPECT_EQ(a.steps[k].command, b.steps[k].command);
    EXPECT_EQ(a.steps[k].joints, b.steps[k].joints);
    EXPECT_EQ(a.steps[k].palm, b.steps[k].palm);
  }
}

fs::path write_three(const std::string& name) {
  const fs::path p = temp_path(name);
  auto w = ds::DatasetWriter::create(p, {10000, R"({"profile":"ideal"})"});
  w.append(make_trial(0, 50));
  w.append(make_trial(1, 40, false));
  w.append(make_trial(2, 60));
  return p;
}

}  // namespace

TEST(Dataset, RoundTrip) {
  const fs::path p = write_three("roundtrip.lncd");
  ds::DatasetReader r(p);
  EXPECT_EQ(r.info().dt_us, 10000u);
  EXPECT_EQ(r.info().description, R"({"profile":"ideal"})");
  EXPECT_TRUE(r.report().warning.empty());
  EXPECT_EQ(r.report().valid_bytes, r.report().file_bytes);
  ASSERT_EQ(r.all_trials().size(), 3u);
  ASSERT_EQ(r.trials().size(), 2u);  // kept only
  expect_same(r.all_trials()[0], make_trial(0, 50));
  expect_same(r.all_trials()[1], make_trial(1, 40, false));
  expect_same(r.all_trials()[2], make_trial(2, 60));
  EXPECT_EQ(r.trials()[1].meta.index, 2u);
}

TEST(Dataset, CreateRefusesExistingFileUnlessOverwrite) {
  const fs::path p = write_three("exists.lncd");
  EXPECT_THROW(ds::DatasetWriter::create(p, {}), ds::DatasetError);
  auto w = ds::DatasetWriter::create(p, {}, true);
  w.close();
  EXPECT_EQ(ds::DatasetReader(p).all_trials().size(), 0u);
}

TEST(Dataset, BadHeaderIsAnError) {
  const fs::path p = temp_path("bad.lncd");
  std::ofstream(p) << "not a dataset at all";
  EXPECT_THROW(ds::DatasetReader{p}, ds::DatasetError);
  const fs::path q = write_three("badcrc.lncd");
  {
    std::fstream f(q, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(20);  // inside the description
    f.put('X');
  }
  EXPECT_THROW(ds::DatasetReader{q}, ds::DatasetError);
}

TEST(Dataset, TornLastRecordIsDroppedAtEveryCutPoint) {
  const fs::path p = write_three("torn_src.lncd");
  const auto full = fs::file_size(p);
  ds::DatasetReader whole(p);
  // Offset where the third record starts = valid end of a two-record file.
  const fs::path two = temp_path("two.lncd");
  {
    auto w = ds::DatasetWriter::create(two, {10000, R"({"profile":"ideal"})"});
    w.append(make_trial(0, 50));
    w.append(make_trial(1, 40, false));
  }
  const auto start3 = fs::file_size(two);
  std::ifstream in(p, std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  for (std::uintmax_t cut :
       {start3 + 1, start3 + 4, start3 + 7, start3 + 8, start3 + 100, full - 4, full - 1}) {
    const fs::path c = temp_path("cut.lncd");
    std::ofstream(c, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(cut));
    ds::DatasetReader r(c);
    ASSERT_EQ(r.all_trials().size(), 2u) << "cut at " << cut;
    EXPECT_FALSE(r.report().warning.empty());
    EXPECT_EQ(r.report().valid_bytes, start3);
    EXPECT_EQ(r.report().dropped_bytes(), cut - start3);
    expect_same(r.all_trials()[1], make_trial(1, 40, false));
  }
}

TEST(Dataset, GarbageAppendedIsDetected) {
  const fs::path p = write_three("garbage.lncd");
  const auto size = fs::file_size(p);
  for (const std::string& junk :
       {std::string("x"), std::string("TRL1\xff\xff\xff\x7f garbage"),
        std::string("TRL1\x30\x00\x00\x00") + std::string(200, '\0'), std::string(5000, '\xab')}) {
    const fs::path g = temp_path("g.lncd");
    fs::copy_file(p, g, fs::copy_options::overwrite_existing);
    std::ofstream(g, std::ios::binary | std::ios::app) << junk;
    ds::DatasetReader r(g);
    EXPECT_EQ(r.all_trials().size(), 3u);
    EXPECT_EQ(r.report().valid_bytes, size);
    EXPECT_FALSE(r.report().warning.empty());
  }
}

TEST(Dataset, ResumeTruncatesTornTailAndAppends) {
  const fs::path p = write_three("resume.lncd");
  const auto size = fs::file_size(p);
  fs::resize_file(p, size - 10);  // torn third record (as after kill -9 mid-write)
  ds::ReadReport rep;
  {
    auto w = ds::DatasetWriter::resume(p, &rep);
    EXPECT_EQ(w.trials_in_file(), 2u);
    EXPECT_EQ(w.indices(), (std::vector<std::uint32_t>{0, 1}));
    EXPECT_FALSE(rep.warning.empty());
    EXPECT_EQ(w.info().description, R"({"profile":"ideal"})");
    w.append(make_trial(2, 60));
    w.append(make_trial(3, 10));
    EXPECT_EQ(w.trials_in_file(), 4u);
  }
  ds::DatasetReader r(p);
  EXPECT_TRUE(r.report().warning.empty());
  ASSERT_EQ(r.all_trials().size(), 4u);
  expect_same(r.all_trials()[2], make_trial(2, 60));
  expect_same(r.all_trials()[3], make_trial(3, 10));
  // Resume of a clean file changes nothing before appending.
  auto w = ds::DatasetWriter::resume(p, &rep);
  EXPECT_TRUE(rep.warning.empty());
  EXPECT_EQ(w.trials_in_file(), 4u);
}

TEST(Dataset, SplitIsByTrialAndSeeded) {
  std::vector<ds::Trial> trials;
  for (std::uint32_t i = 0; i < 50; ++i) trials.push_back(make_trial(i, 3));
  const auto a = ds::split(trials, 0.7, 42), b = ds::split(trials, 0.7, 42), c = ds::split(trials, 0.7, 43);
  EXPECT_EQ(a.train.size(), 35u);
  EXPECT_EQ(a.test.size(), 15u);
  auto ids = [](const std::vector<ds::Trial>& v) {
    std::vector<std::uint32_t> out;
    for (const auto& t : v) out.push_back(t.meta.index);
    return out;
  };
  EXPECT_EQ(ids(a.train), ids(b.train));
  EXPECT_EQ(ids(a.test), ids(b.test));
  EXPECT_NE(ids(a.train), ids(c.train));
  std::set<std::uint32_t> all;
  for (auto i : ids(a.train)) all.insert(i);
  for (auto i : ids(a.test)) EXPECT_TRUE(all.insert(i).second) << "trial in both parts";
  EXPECT_EQ(all.size(), 50u);
  for (const auto& t : a.test) expect_same(t, make_trial(t.meta.index, 3));  // whole trials, untouched
  auto tr = ids(a.train);
  EXPECT_TRUE(std::is_sorted(tr.begin(), tr.end()));  // file order kept
  EXPECT_THROW(ds::split(trials, 1.0, 1), ds::DatasetError);
}

TEST(Dataset, CliSplitInfoAndCsv) {
  const fs::path p = write_three("cli.lncd");
  std::ostringstream out, err;
  const fs::path a = temp_path("a.lncd"), b = temp_path("b.lncd"), csv = temp_path("x.csv");
  ASSERT_EQ(ds::cli_split(p, a, b, 0.5, 7, out, err), lancio::host::ExitCode::ok) << err.str();
  EXPECT_EQ(ds::DatasetReader(a).trials().size() + ds::DatasetReader(b).trials().size(), 2u);
  ASSERT_EQ(ds::cli_info(p, true, out, err), lancio::host::ExitCode::ok);
  EXPECT_NE(out.str().find("\"discarded\": 1"), std::string::npos) << out.str();
  ASSERT_EQ(ds::cli_export_csv(p, csv, out, err), lancio::host::ExitCode::ok);
  std::ifstream f(csv);
  std::string line;
  std::getline(f, line);
  EXPECT_EQ(line.rfind("trial,index,step,t,kept,u0,", 0), 0u);
  std::size_t rows = 0;
  while (std::getline(f, line)) ++rows;
  EXPECT_EQ(rows, 150u);
  EXPECT_EQ(ds::cli_info(temp_path("missing.lncd"), false, out, err), lancio::host::ExitCode::refused);
}

TEST(Dataset, CliMergeConcatenatesAndRefusesWhatItCannotDo) {
  const fs::path a = write_three("merge-a.lncd"), b = write_three("merge-b.lncd");
  const fs::path m = temp_path("merged.lncd");
  std::ostringstream out, err;
  ASSERT_EQ(ds::cli_merge({a.string(), b.string()}, m, out, err), lancio::host::ExitCode::ok) << err.str();
  ds::DatasetReader r(m);
  ASSERT_EQ(r.all_trials().size(), 6u);  // kept and discarded, in input order
  EXPECT_EQ(r.trials().size(), 4u);
  expect_same(r.all_trials()[3], make_trial(0, 50));
  expect_same(r.all_trials()[4], make_trial(1, 40, false));
  EXPECT_NE(r.info().description.find(R"(\"profile\":\"ideal\")"), std::string::npos) << r.info().description;
  EXPECT_NE(r.info().description.find("merge-b.lncd"), std::string::npos);
  // An existing output is refused and left as it was.
  const auto size = fs::file_size(m);
  EXPECT_EQ(ds::cli_merge({a.string(), b.string()}, m, out, err), lancio::host::ExitCode::refused);
  EXPECT_NE(err.str().find("exists"), std::string::npos) << err.str();
  EXPECT_EQ(fs::file_size(m), size);
  // A different step is refused, nothing written.
  const fs::path c = temp_path("merge-c.lncd"), m2 = temp_path("merged2.lncd");
  {
    auto w = ds::DatasetWriter::create(c, {20000, "{}"});
    w.append(make_trial(0, 10));
  }
  std::ostringstream err2;
  EXPECT_EQ(ds::cli_merge({a.string(), c.string()}, m2, out, err2), lancio::host::ExitCode::refused);
  EXPECT_NE(err2.str().find("20000"), std::string::npos) << err2.str();
  EXPECT_FALSE(fs::exists(m2));
}
