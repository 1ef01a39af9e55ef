// The search's journal and the run record it shares with the MPI transport (journal.hpp).
#include "journal.hpp"

#include <fcntl.h>
#include <sodium.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>

#include <fmt/format.h>

#include "lancio/host/dataset.hpp"

namespace lancio::select::detail {
namespace {

constexpr const char* kJournalName = "lancio select journal";
constexpr int kJournalVersion = 1;

// Doubles as JSON numbers (nlohmann writes the shortest text that reads back to the same bits); the
// non-finite ones, which JSON has no number for, as text.
nlohmann::json number(double x) {
  if (std::isnan(x)) return "nan";
  if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
  return x;
}
double number_of(const nlohmann::json& j, const char* key) {
  const auto& v = j.at(key);
  if (v.is_number()) return v.get<double>();
  const std::string s = v.get<std::string>();
  if (s == "nan") return std::numeric_limits<double>::quiet_NaN();
  if (s == "inf") return std::numeric_limits<double>::infinity();
  if (s == "-inf") return -std::numeric_limits<double>::infinity();
  throw std::runtime_error(fmt::format("{}: not a number: {}", key, s));
}

std::string base64(const std::vector<std::uint8_t>& bytes) {
  std::string out(sodium_base64_encoded_len(bytes.size(), sodium_base64_VARIANT_ORIGINAL), '\0');
  sodium_bin2base64(out.data(), out.size(), bytes.data(), bytes.size(), sodium_base64_VARIANT_ORIGINAL);
  out.resize(std::strlen(out.c_str()));
  return out;
}
std::vector<std::uint8_t> unbase64(const std::string& text) {
  std::vector<std::uint8_t> out(text.size() / 4 * 3 + 3);
  std::size_t n = 0;
  if (sodium_base642bin(out.data(), out.size(), text.data(), text.size(), nullptr, &n, nullptr,
                        sodium_base64_VARIANT_ORIGINAL) != 0)
    throw std::runtime_error("model: not base64");
  out.resize(n);
  return out;
}

void fnv(std::uint64_t& h, const void* p, std::size_t n) {
  const auto* b = static_cast<const unsigned char*>(p);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= b[i];
    h *= 0x100000001b3ULL;
  }
}

void write_all(int fd, const std::string& text, const std::string& path) {
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t w = ::write(fd, text.data() + done, text.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
    done += static_cast<std::size_t>(w);
  }
  if (::fsync(fd) != 0)
    throw std::runtime_error(fmt::format("cannot write {}: {}", path, std::strerror(errno)));
}

}  // namespace

std::string encode_record(const RunRecord& r, const Config& config) {
  const Run& run = r.run;
  nlohmann::json j = {{"config_index", r.config},
                      {"repeat", r.repeat},
                      {"config", to_json(config)},
                      {"seed", run.seed},
                      {"val_loss", number(run.val_loss)},
                      {"train_loss", number(run.train_loss)},
                      {"rmse_mm", number(run.rmse_mm)},
                      {"mean_error_mm", number(run.mean_error_mm)},
                      {"final_error_mm", number(run.final_error_mm)},
                      {"epochs", run.epochs},
                      {"best_epoch", run.best_epoch},
                      {"seconds", number(run.seconds)},
                      {"stop", run.stop},
                      {"error", r.error},
                      {"model", nullptr}};
  if (r.model) {
    std::vector<std::uint8_t> bytes(model::serialized_size(*r.model));
    // A model that fails the model check (non-finite weights) cannot be written: the run keeps its figures.
    if (!bytes.empty() && model::serialize(*r.model, bytes) == bytes.size()) j["model"] = base64(bytes);
  }
  return j.dump();
}

RunRecord decode_record(const std::string& line) {
  RunRecord r;
  try {
    const nlohmann::json j = nlohmann::json::parse(line);
    r.config = j.at("config_index").get<int>();
    r.repeat = j.at("repeat").get<int>();
    Run& run = r.run;
    run.seed = j.at("seed").get<std::uint64_t>();
    run.val_loss = number_of(j, "val_loss");
    run.train_loss = number_of(j, "train_loss");
    run.rmse_mm = number_of(j, "rmse_mm");
    run.mean_error_mm = number_of(j, "mean_error_mm");
    run.final_error_mm = number_of(j, "final_error_mm");
    run.epochs = j.at("epochs").get<int>();
    run.best_epoch = j.at("best_epoch").get<int>();
    run.seconds = number_of(j, "seconds");
    run.stop = j.at("stop").get<std::string>();
    r.error = j.at("error").get<std::string>();
    if (!j.at("model").is_null()) {
      const std::vector<std::uint8_t> bytes = unbase64(j.at("model").get<std::string>());
      auto m = std::make_unique<model::Model>();
      model::ModelError e;
      if (!model::parse(bytes, *m, e))
        throw std::runtime_error(fmt::format("model: {} {}", e.field, e.reason));
      r.model = std::move(m);
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(e.what());
  }
  return r;
}

nlohmann::json search_identity(const Options& o, std::uint64_t digest) {
  nlohmann::json j = {{"journal", kJournalName},
                      {"version", kJournalVersion},
                      {"kind", o.kind == Kind::lstm ? "lstm" : "narx"},
                      {"seed", o.seed},
                      {"ratio", o.ratio},
                      {"split_seed", o.split_seed},
                      {"data_digest", fmt::format("{:016x}", digest)}};
  if (o.kind == Kind::lstm) {
    j["max_epochs"] = o.max_epochs;
    j["patience"] = o.patience;
    if (o.command_integral) j["command_integral"] = true;  // absent in journals from before the option
  } else {
    j["narx_epochs"] = o.narx_epochs;
  }
  return j;
}

std::uint64_t data_digest(const std::vector<dataset::Trial>& train, const std::vector<dataset::Trial>& val) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (const auto* set : {&train, &val}) {
    const std::uint64_t n = set->size();
    fnv(h, &n, sizeof n);
    for (const dataset::Trial& t : *set) {
      const std::uint64_t steps = t.steps.size();
      fnv(h, &steps, sizeof steps);
      for (const dataset::Step& s : t.steps) {
        fnv(h, s.command.data(), sizeof s.command);
        fnv(h, s.joints.data(), sizeof s.joints);
        fnv(h, s.palm.data(), sizeof s.palm);
      }
    }
  }
  return h;
}

Journal::Journal(std::string path, const nlohmann::json& identity, bool resume) : path_(std::move(path)) {
  if (sodium_init() < 0) throw std::runtime_error("libsodium cannot be initialised");
  const bool exists = std::filesystem::exists(path_);
  if (exists && !resume)
    throw std::runtime_error(
        fmt::format("{} exists: add --resume to continue that search, or give another --journal", path_));
  if (!exists) {
    const int fd = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0) throw std::runtime_error(fmt::format("cannot create {}: {}", path_, std::strerror(errno)));
    try {
      write_all(fd, identity.dump() + "\n", path_);
    } catch (...) {
      ::close(fd);
      throw;
    }
    ::close(fd);
    return;
  }
  std::ifstream f(path_, std::ios::binary);
  if (!f) throw std::runtime_error(fmt::format("cannot read {}", path_));
  const std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::vector<std::string> lines;
  std::size_t at = 0, complete = 0;  // complete: bytes up to the last newline
  while (at < text.size()) {
    const std::size_t nl = text.find('\n', at);
    if (nl == std::string::npos) {
      lines.push_back(text.substr(at));
      break;
    }
    lines.push_back(text.substr(at, nl - at));
    at = nl + 1;
    complete = at;
  }
  if (lines.empty()) throw std::runtime_error(fmt::format("{}: empty, not a lancio select journal", path_));
  nlohmann::json head;
  try {
    head = nlohmann::json::parse(lines[0]);
  } catch (const nlohmann::json::exception&) {
    throw std::runtime_error(fmt::format("{}: line 1 is not a lancio select journal header", path_));
  }
  if (!head.is_object() || head.value("journal", "") != kJournalName)
    throw std::runtime_error(fmt::format("{}: not a lancio select journal", path_));
  if (complete == 0) throw std::runtime_error(fmt::format("{}: the header line is incomplete", path_));
  for (const auto& [key, value] : identity.items())
    if (!head.contains(key) || head[key] != value)
      throw std::runtime_error(fmt::format("{} is the journal of another search: {} is {} there, {} here",
                                           path_, key, head.contains(key) ? head[key].dump() : "missing",
                                           value.dump()));
  const bool torn = complete < text.size();
  for (std::size_t i = 1; i < lines.size(); ++i) {
    const bool last = i + 1 == lines.size();
    if (last && torn) break;
    try {
      (void)decode_record(lines[i]);
    } catch (const std::exception& e) {
      throw std::runtime_error(fmt::format("{}: line {} is not a run record ({})", path_, i + 1, e.what()));
    }
    lines_.push_back(lines[i]);
  }
  runs_ = lines_.size();
  if (torn) {
    // A crash while a line was written: cut it (its run is trained again) so that appending starts a new
    // line.
    if (::truncate(path_.c_str(), static_cast<off_t>(complete)) != 0)
      throw std::runtime_error(
          fmt::format("cannot cut the torn last line of {}: {}", path_, std::strerror(errno)));
    warning_ = fmt::format(
        "warning: {}: cut a torn last line of {} bytes (a run that was being written when the "
        "search stopped; it is trained again)\n",
        path_, text.size() - complete);
  }
}

void Journal::append(const std::string& line) {
  const int fd = ::open(path_.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(fmt::format("cannot write {}: {}", path_, std::strerror(errno)));
  try {
    write_all(fd, line + "\n", path_);
  } catch (...) {
    ::close(fd);
    throw;
  }
  ::close(fd);
  ++runs_;
}

}  // namespace lancio::select::detail
