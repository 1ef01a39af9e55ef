// Damaged datasets: every record is checked on its own, so one bad record costs that record only. Bit flips
// in each region of a record, a fuzz-like loop of random flips, torn tails, resume, repair, the CLI's exit
// codes, and a version 1 file written by the old code (data/dataset_v1.lncd).
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "lancio/host/dataset.hpp"

namespace ds = lancio::dataset;
namespace fs = std::filesystem;

namespace {

fs::path temp_path(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("lancio_ds_corrupt_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path p = dir / name;
  fs::remove(p);
  return p;
}

// The same trials as tests/host_learning/data/dataset_v1.lncd was written with (by the code before version
// 2).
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
    for (int j = 0; j < 7; ++j) {
      s.command[j] = index * 0.5 + k * 0.1 + j;
      s.joints[j] = -static_cast<double>(k) - j * 0.25;
    }
    s.palm = {0.1 + 1e-4 * k, 0.55 + index * 1e-3, 0.26 - 1e-5 * k};
    t.steps.push_back(s);
  }
  return t;
}

bool same(const ds::Trial& a, const ds::Trial& b) {
  if (a.meta.index != b.meta.index || a.meta.seed != b.meta.seed || a.meta.sinusoids != b.meta.sinusoids ||
      a.meta.modes != b.meta.modes || a.meta.kept != b.meta.kept || a.meta.reason != b.meta.reason ||
      a.steps.size() != b.steps.size())
    return false;
  for (std::size_t k = 0; k < a.steps.size(); ++k)
    if (a.steps[k].command != b.steps[k].command || a.steps[k].joints != b.steps[k].joints ||
        a.steps[k].palm != b.steps[k].palm)
      return false;
  return true;
}

std::vector<std::uint8_t> bytes_of(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& b) {
  std::ofstream(p, std::ios::binary | std::ios::trunc)
      .write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

// A multi-trial file and where each record starts and ends.
struct Sample {
  fs::path path;
  std::vector<ds::Trial> trials;
  std::vector<std::uint64_t> start, end;  // per record
  std::vector<std::uint8_t> bytes;
};

Sample make_sample(const std::string& name, std::uint32_t n = 8) {
  Sample s;
  s.path = temp_path(name);
  auto w = ds::DatasetWriter::create(s.path, {10000, R"({"profile":"ideal"})"});
  for (std::uint32_t i = 0; i < n; ++i) {
    s.trials.push_back(make_trial(i, 20 + 5 * i, i % 3 != 1));
    s.start.push_back(fs::file_size(s.path));
    w.append(s.trials.back());
    s.end.push_back(fs::file_size(s.path));
  }
  w.close();
  s.bytes = bytes_of(s.path);
  return s;
}

// Which record holds byte `at` (npos for the file header).
std::size_t record_at(const Sample& s, std::uint64_t at) {
  for (std::size_t i = 0; i < s.start.size(); ++i)
    if (at >= s.start[i] && at < s.end[i]) return i;
  return std::string::npos;
}

// Reads `bytes` as a dataset and checks that every trial whose record was not touched is there, unchanged and
// in order; returns how many readable trials there were.
std::size_t expect_intact(const Sample& s, const fs::path& p, std::size_t damaged, const std::string& what) {
  ds::DatasetReader r(p);
  std::size_t k = 0;
  for (std::size_t i = 0; i < s.trials.size(); ++i) {
    if (i == damaged) continue;
    EXPECT_LT(k, r.all_trials().size()) << what << ": trial " << i << " lost";
    if (k >= r.all_trials().size()) return r.all_trials().size();
    EXPECT_TRUE(same(r.all_trials()[k], s.trials[i])) << what << ": trial " << i << " differs";
    ++k;
  }
  EXPECT_EQ(r.all_trials().size(), k) << what;  // nothing read from the damaged record (the CRCs caught it)
  return r.all_trials().size();
}

}  // namespace

TEST(DatasetCorrupt, NewFilesAreVersion2) {
  const Sample s = make_sample("v2.lncd", 2);
  ds::DatasetReader r(s.path);
  EXPECT_EQ(r.report().version, 2);
  EXPECT_EQ(s.bytes[4], 2);
  EXPECT_EQ(std::string(s.bytes.begin() + static_cast<long>(s.start[0]),
                        s.bytes.begin() + static_cast<long>(s.start[0]) + 4),
            "TRL2");
}

// One flipped bit in each region of a record in the middle and of the last record: the record is skipped and
// reported where it is, every other trial is read, `info` exits 1 (0 with --allow-skipped), resume keeps the
// bytes as they are and appends.
TEST(DatasetCorrupt, OneBitInEachRegionOfARecordCostsThatRecordOnly) {
  const Sample s = make_sample("regions.lncd");
  struct Region {
    const char* name;
    std::uint64_t offset;  // from the record's start (negative from its end when from_end)
    bool from_end;
  };
  const Region regions[] = {
      {"magic", 1, false},           {"payload length", 5, false},      {"header CRC", 9, false},
      {"payload: index", 12, false}, {"payload: kept flag", 25, false}, {"payload: steps", 200, false},
      {"payload CRC", 2, true}};
  for (const std::size_t victim : {std::size_t{3}, s.trials.size() - 1}) {
    for (const Region& g : regions) {
      const std::string what = std::string(g.name) + " of record " + std::to_string(victim);
      const std::uint64_t at = g.from_end ? s.end[victim] - g.offset : s.start[victim] + g.offset;
      ASSERT_LT(at, s.end[victim]);
      std::vector<std::uint8_t> b = s.bytes;
      b[at] ^= 0x10;
      const fs::path p = temp_path("flip.lncd");
      write_bytes(p, b);

      EXPECT_EQ(expect_intact(s, p, victim, what), s.trials.size() - 1) << what;
      ds::DatasetReader r(p);
      ASSERT_EQ(r.report().skipped.size(), 1u) << what;
      EXPECT_EQ(r.report().skipped[0].offset, s.start[victim]) << what;
      EXPECT_EQ(r.report().skipped[0].bytes, s.end[victim] - s.start[victim]) << what;
      EXPECT_EQ(r.report().torn_bytes, 0u) << what << ": a damaged complete record is not a torn one";
      EXPECT_NE(r.report().warning.find("WARNING"), std::string::npos) << what;
      EXPECT_NE(r.report().warning.find("at byte " + std::to_string(s.start[victim])), std::string::npos)
          << what;

      std::ostringstream out, err;
      EXPECT_EQ(ds::cli_info(p, true, out, err), lancio::host::ExitCode::refused) << what;
      EXPECT_NE(out.str().find("\"skipped_records\": 1"), std::string::npos) << what;
      EXPECT_NE(err.str().find("--allow-skipped"), std::string::npos) << err.str();
      std::ostringstream out2, err2;
      EXPECT_EQ(ds::cli_info(p, false, out2, err2, /*allow_skipped=*/true), lancio::host::ExitCode::ok)
          << what;
      EXPECT_NE(out2.str().find("1 unreadable"), std::string::npos) << out2.str();

      // split: the readable kept trials, said loudly.
      const fs::path tr = temp_path("tr.lncd"), te = temp_path("te.lncd");
      std::ostringstream out3, err3;
      ASSERT_EQ(ds::cli_split(p, tr, te, 0.5, 3, out3, err3), lancio::host::ExitCode::ok) << err3.str();
      EXPECT_NE(err3.str().find("WARNING"), std::string::npos) << what;
      std::size_t kept = 0;
      for (std::size_t i = 0; i < s.trials.size(); ++i) kept += i != victim && s.trials[i].meta.kept;
      EXPECT_EQ(ds::DatasetReader(tr).trials().size() + ds::DatasetReader(te).trials().size(), kept) << what;

      // resume: nothing is cut (the file is complete), the trial is recorded again at the end.
      {
        ds::ReadReport rep;
        auto w = ds::DatasetWriter::resume(p, &rep);
        EXPECT_EQ(fs::file_size(p), s.bytes.size()) << what << ": resume removed bytes";
        EXPECT_EQ(w.trials_in_file(), s.trials.size() - 1);
        EXPECT_EQ(std::count(w.indices().begin(), w.indices().end(), s.trials[victim].meta.index), 0);
        w.append(s.trials[victim]);
      }
      const auto after = bytes_of(p);
      ASSERT_GT(after.size(), b.size());
      EXPECT_TRUE(std::equal(b.begin(), b.end(), after.begin())) << what << ": resume changed recorded bytes";
      ds::DatasetReader again(p);
      EXPECT_EQ(again.all_trials().size(), s.trials.size()) << what;
      EXPECT_TRUE(same(again.all_trials().back(), s.trials[victim])) << what;
      EXPECT_EQ(again.report().skipped.size(), 1u) << what;  // the damaged copy stays where it was
    }
  }
}

// Random single-bit flips anywhere in the records: no intact trial is ever lost, by a reader or by resume.
TEST(DatasetCorrupt, RandomBitFlipsNeverLoseAnIntactTrial) {
  const Sample s = make_sample("fuzz.lncd");
  std::mt19937_64 rng(20240611);
  std::uniform_int_distribution<std::uint64_t> where(s.start[0], s.bytes.size() - 1);
  std::uniform_int_distribution<int> bit(0, 7);
  for (int round = 0; round < 300; ++round) {
    const std::uint64_t at = where(rng);
    const int k = bit(rng);
    const std::string what = "flip of bit " + std::to_string(k) + " at byte " + std::to_string(at);
    std::vector<std::uint8_t> b = s.bytes;
    b[at] ^= static_cast<std::uint8_t>(1u << k);
    const fs::path p = temp_path("fuzz_flip.lncd");
    write_bytes(p, b);
    const std::size_t victim = record_at(s, at);
    EXPECT_EQ(expect_intact(s, p, victim, what), s.trials.size() - 1) << what;
    {
      auto w = ds::DatasetWriter::resume(p);
      EXPECT_EQ(w.trials_in_file(), s.trials.size() - 1) << what;
    }
    EXPECT_EQ(bytes_of(p), b) << what << ": resume changed the file";
    if (HasFailure()) break;
  }
}

// Two flips in two records: both are skipped, the rest read.
TEST(DatasetCorrupt, TwoDamagedRecordsAreBothReported) {
  const Sample s = make_sample("two.lncd");
  std::vector<std::uint8_t> b = s.bytes;
  b[s.start[2] + 5] ^= 1;    // a length
  b[s.start[5] + 100] ^= 4;  // a payload
  const fs::path p = temp_path("two_flip.lncd");
  write_bytes(p, b);
  ds::DatasetReader r(p);
  EXPECT_EQ(r.all_trials().size(), s.trials.size() - 2);
  ASSERT_EQ(r.report().skipped.size(), 2u);
  EXPECT_EQ(r.report().skipped[0].offset, s.start[2]);
  EXPECT_EQ(r.report().skipped[1].offset, s.start[5]);
  EXPECT_EQ(r.report().skipped_bytes(), (s.end[2] - s.start[2]) + (s.end[5] - s.start[5]));
}

// A file header flip is refused with a clear error; resume refuses too and changes nothing.
TEST(DatasetCorrupt, DamagedFileHeaderIsRefusedAndLeftAlone) {
  const Sample s = make_sample("hdr.lncd", 3);
  for (std::uint64_t at = 0; at < s.start[0]; ++at) {
    std::vector<std::uint8_t> b = s.bytes;
    b[at] ^= 0x01;
    const fs::path p = temp_path("hdr_flip.lncd");
    write_bytes(p, b);
    EXPECT_THROW(ds::DatasetReader{p}, ds::DatasetError) << "byte " << at;
    EXPECT_THROW(ds::DatasetWriter::resume(p), ds::DatasetError) << "byte " << at;
    EXPECT_EQ(bytes_of(p), b);
    std::ostringstream out, err;
    EXPECT_EQ(ds::cli_info(p, false, out, err), lancio::host::ExitCode::refused);
    EXPECT_NE(err.str().find("error:"), std::string::npos);
  }
}

// A damaged record followed by a torn one: resume cuts the torn one only.
TEST(DatasetCorrupt, ResumeCutsOnlyTheTornTail) {
  const Sample s = make_sample("torn.lncd");
  std::vector<std::uint8_t> b = s.bytes;
  b[s.start[6] + 40] ^= 0x80;
  b.resize(s.start[7] + 30);  // the last record torn
  const fs::path p = temp_path("torn_flip.lncd");
  write_bytes(p, b);
  ds::DatasetReader r(p);
  EXPECT_EQ(r.all_trials().size(), 6u);
  EXPECT_EQ(r.report().skipped.size(), 1u);
  EXPECT_EQ(r.report().torn_bytes, 30u);
  ds::ReadReport rep;
  { auto w = ds::DatasetWriter::resume(p, &rep); }
  EXPECT_EQ(fs::file_size(p), s.start[7]);
  EXPECT_NE(rep.warning.find("cut for resume"), std::string::npos) << rep.warning;
  const auto after = bytes_of(p);
  EXPECT_TRUE(std::equal(after.begin(), after.end(), b.begin()));
}

// repair: unreadable bytes and the torn tail to side files (byte for byte), the readable records unchanged.
TEST(DatasetCorrupt, RepairMovesTheUnreadableBytesAside) {
  const Sample s = make_sample("repair.lncd");
  std::vector<std::uint8_t> b = s.bytes;
  b[s.start[1] + 60] ^= 0x02;
  b.resize(s.start[7] + 17);
  const fs::path p = temp_path("repair_flip.lncd");
  write_bytes(p, b);
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    if (e.path().filename().string().rfind("repair_flip.lncd.", 0) == 0) fs::remove(e.path());
  std::ostringstream out, err;
  ASSERT_EQ(ds::cli_repair(p, out, err), lancio::host::ExitCode::ok) << err.str();
  ds::DatasetReader r(p);
  EXPECT_TRUE(r.report().warning.empty()) << r.report().warning;
  ASSERT_EQ(r.all_trials().size(), 6u);
  for (std::size_t i = 0, k = 0; i < 7; ++i) {
    if (i == 1) continue;
    EXPECT_TRUE(same(r.all_trials()[k++], s.trials[i])) << i;
  }
  const auto moved1 = bytes_of(p.string() + ".unreadable-at-" + std::to_string(s.start[1]));
  EXPECT_EQ(moved1, std::vector<std::uint8_t>(b.begin() + static_cast<long>(s.start[1]),
                                              b.begin() + static_cast<long>(s.end[1])));
  const auto moved2 = bytes_of(p.string() + ".unreadable-at-" + std::to_string(s.start[7]));
  EXPECT_EQ(moved2.size(), 17u);
  std::ostringstream out2, err2;
  EXPECT_EQ(ds::cli_repair(p, out2, err2), lancio::host::ExitCode::ok);
  EXPECT_NE(out2.str().find("nothing to repair"), std::string::npos);
}

TEST(DatasetCorrupt, SplitOfFewerThanTwoReadableTrialsIsAnError) {
  const fs::path p = temp_path("one.lncd");
  ds::write_dataset(p, {}, {make_trial(0, 10), make_trial(1, 10, false)});
  std::ostringstream out, err;
  EXPECT_EQ(ds::cli_split(p, temp_path("a.lncd"), temp_path("b.lncd"), 0.7, 1, out, err),
            lancio::host::ExitCode::refused);
  EXPECT_NE(err.str().find("1 readable kept trial"), std::string::npos) << err.str();
  EXPECT_FALSE(fs::exists(temp_path("a.lncd")));
}

// A version 1 file written by the code before version 2: read, resumed (records appended in version 1), and a
// torn version 1 record is kept aside before it is cut (version 1 cannot prove a record torn).
TEST(DatasetCorrupt, Version1FileWrittenByTheOldCodeStillReadsAndResumes) {
  const fs::path src = fs::path(LANCIO_TEST_DATA_DIR) / "dataset_v1.lncd";
  const fs::path p = temp_path("v1.lncd");
  fs::copy_file(src, p);
  const std::vector<ds::Trial> want = {make_trial(0, 50), make_trial(1, 40, false), make_trial(2, 60),
                                       make_trial(3, 30)};
  {
    ds::DatasetReader r(p);
    EXPECT_EQ(r.report().version, 1);
    EXPECT_TRUE(r.report().warning.empty()) << r.report().warning;
    ASSERT_EQ(r.all_trials().size(), 4u);
    for (std::size_t i = 0; i < 4; ++i) EXPECT_TRUE(same(r.all_trials()[i], want[i])) << i;
    EXPECT_EQ(r.info().description, R"({"profile":"ideal"})");
  }
  {
    auto w = ds::DatasetWriter::resume(p);
    w.append(make_trial(4, 12));
  }
  const auto grown = bytes_of(p);
  {
    ds::DatasetReader r(p);
    EXPECT_EQ(r.report().version, 1);
    ASSERT_EQ(r.all_trials().size(), 5u);
    EXPECT_TRUE(same(r.all_trials()[4], make_trial(4, 12)));
  }
  // A flip in the middle record of the old file: skipped, the others read.
  std::vector<std::uint8_t> b = grown;
  const auto size_v1 = fs::file_size(src);
  b[size_v1 - 100] ^= 0x08;  // inside trial 3, the last of the old file
  write_bytes(p, b);
  {
    ds::DatasetReader r(p);
    EXPECT_EQ(r.all_trials().size(), 4u);
    EXPECT_EQ(r.report().skipped.size(), 1u);
    EXPECT_TRUE(same(r.all_trials()[3], make_trial(4, 12)));
  }
  // Torn last record of a version 1 file: cut by resume, its bytes saved first.
  b = grown;
  b.resize(b.size() - 9);
  write_bytes(p, b);
  const fs::path aside = p.string() + ".torn-at-" + std::to_string(size_v1);
  fs::remove(aside);
  ds::ReadReport rep;
  { auto w = ds::DatasetWriter::resume(p, &rep); }
  EXPECT_EQ(fs::file_size(p), size_v1);
  EXPECT_EQ(bytes_of(aside), std::vector<std::uint8_t>(b.begin() + static_cast<long>(size_v1), b.end()));
  EXPECT_NE(rep.warning.find(aside.string()), std::string::npos) << rep.warning;
}

// A create that fails before its header is whole leaves nothing at PATH (the header is linked into place), so
// a new session and --resume both stay possible.
TEST(DatasetCorrupt, FailedCreateLeavesNoHeaderlessFile) {
  const fs::path p = temp_path("failed_create.lncd");
  ds::DatasetInfo info;
  info.description.assign(ds::kMaxDescriptionBytes + 1, 'x');
  EXPECT_THROW(ds::DatasetWriter::create(p, info), ds::DatasetError);
  EXPECT_FALSE(fs::exists(p)) << "a file without a header was left at the dataset's path";
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    EXPECT_EQ(e.path().filename().string().find("failed_create.lncd.creating"), std::string::npos)
        << e.path();
  // The path is free: the session can start.
  auto w = ds::DatasetWriter::create(p, {});
  w.close();
  EXPECT_EQ(ds::DatasetReader(p).all_trials().size(), 0u);
  EXPECT_THROW(ds::DatasetWriter::create(p, {}), ds::DatasetError);  // and an existing one is still refused
}
