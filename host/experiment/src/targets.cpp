// Targets (Table 4.1, CSV files, the throw's floor targets), horizon lists, and the thesis's published
// results.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "lancio/common/quote.hpp"
#include "lancio/host/experiment.hpp"

namespace lancio::experiment {

namespace {

// Table 4.1 (m): target, X, Y, Z. The AmpMove columns are distances to SETUP, recomputed where needed.
struct ThesisTarget {
  const char* name;
  Vec3 xyz;
};
constexpr ThesisTarget kTable41[] = {
    {"SETUP", robot::kSetupPalm},     {"02", {0.1172, 0.5698, 0.2724}}, {"03", {0.1155, 0.5792, 0.2783}},
    {"04", {0.1212, 0.5846, 0.2806}}, {"05", {0.1024, 0.6130, 0.2991}}, {"06", {0.1300, 0.6322, 0.2893}},
    {"07", {0.0972, 0.6572, 0.3188}}, {"08", {0.1080, 0.6752, 0.3041}}, {"09", {0.1110, 0.6919, 0.3090}},
    {"10", {0.1284, 0.7003, 0.2972}},
};

// Tables 4.2-4.11: per target (Table 4.1 order), rows NARX 50, LSTM 50, NARX 100, LSTM 100, NARX 200, LSTM
// 200: X, Y, Z, dXYZ, dYZ (m), as printed.
struct Row {
  double x, y, z, dxyz, dyz;
};
constexpr Row kTables[10][6] = {
    {{0.1183, 0.5562, 0.2619, 0.0051, 0.0028},
     {0.1167, 0.5477, 0.2557, 0.0135, 0.0132},
     {0.1165, 0.5530, 0.2597, 0.0056, 0.0054},
     {0.1153, 0.5426, 0.2515, 0.0198, 0.0198},
     {0.1167, 0.5579, 0.2633, 0.0027, 0.0006},
     {0.1151, 0.5445, 0.2528, 0.0176, 0.0176}},  // 4.2 SETUP
    {{0.1191, 0.5711, 0.2718, 0.0024, 0.0014},
     {0.1177, 0.5571, 0.2626, 0.0159, 0.0159},
     {0.1178, 0.5732, 0.2730, 0.0035, 0.0035},
     {0.1175, 0.5555, 0.2615, 0.0179, 0.0179},
     {0.1196, 0.5685, 0.2693, 0.0040, 0.0033},
     {0.1167, 0.5481, 0.2556, 0.0273, 0.0273}},  // 4.3 02
    {{0.1188, 0.5779, 0.2758, 0.0042, 0.0027},
     {0.1175, 0.5639, 0.2677, 0.0186, 0.0185},
     {0.1195, 0.5759, 0.2742, 0.0065, 0.0052},
     {0.1177, 0.5589, 0.2640, 0.0249, 0.0248},
     {0.1207, 0.5723, 0.2715, 0.0109, 0.0096},
     {0.1170, 0.5547, 0.2609, 0.0301, 0.0301}},  // 4.4 03
    {{0.1233, 0.5843, 0.2783, 0.0031, 0.0023},
     {0.1194, 0.5710, 0.2713, 0.0164, 0.0163},
     {0.1208, 0.5898, 0.2815, 0.0052, 0.0052},
     {0.1186, 0.5787, 0.2765, 0.0075, 0.0071},
     {0.1228, 0.5849, 0.2776, 0.0034, 0.0030},
     {0.1196, 0.5702, 0.2708, 0.0174, 0.0174}},  // 4.5 04
    {{0.1077, 0.6149, 0.2988, 0.0056, 0.0018},
     {0.1071, 0.6206, 0.3011, 0.0091, 0.0078},
     {0.1089, 0.6179, 0.3007, 0.0084, 0.0050},
     {0.1094, 0.6179, 0.3003, 0.0086, 0.0050},
     {0.1074, 0.6200, 0.3021, 0.0090, 0.0076},
     {0.1030, 0.6000, 0.2930, 0.0144, 0.0144}},  // 4.6 05
    {{0.1300, 0.6202, 0.2887, 0.0116, 0.0116},
     {0.1244, 0.6243, 0.2933, 0.0104, 0.0088},
     {0.1303, 0.6348, 0.2921, 0.0041, 0.0040},
     {0.1275, 0.6303, 0.2937, 0.0053, 0.0047},
     {0.1329, 0.6446, 0.2940, 0.0140, 0.0135},
     {0.1297, 0.6241, 0.2903, 0.0081, 0.0081}},  // 4.7 06
    {{0.1073, 0.6536, 0.3123, 0.0060, 0.0046},
     {0.1081, 0.6556, 0.3126, 0.0126, 0.0064},
     {0.0990, 0.6453, 0.3135, 0.0132, 0.0130},
     {0.1095, 0.6623, 0.3155, 0.0137, 0.0060},
     {0.0965, 0.6346, 0.3106, 0.0241, 0.0241},
     {0.1091, 0.6456, 0.3115, 0.0182, 0.0137}},  // 4.8 07
    {{0.1139, 0.6700, 0.3107, 0.0048, 0.0044},
     {0.1138, 0.6794, 0.3125, 0.0110, 0.0094},
     {0.1197, 0.6824, 0.3116, 0.0123, 0.0087},
     {0.1219, 0.6578, 0.3036, 0.0223, 0.0174},
     {0.1246, 0.6428, 0.2999, 0.0353, 0.0327},
     {0.1259, 0.6351, 0.2958, 0.0447, 0.0409}},  // 4.9 08
    {{0.1141, 0.6799, 0.3131, 0.0114, 0.0114},
     {0.1150, 0.6742, 0.3104, 0.0181, 0.0176},
     {0.1203, 0.6992, 0.3125, 0.0114, 0.0079},
     {0.1207, 0.6942, 0.3074, 0.0101, 0.0028},
     {0.1207, 0.6780, 0.3098, 0.0161, 0.0137},   // printed "NARX 100" a second time: the 200 row
     {0.1238, 0.6503, 0.3000, 0.0443, 0.0424}},  // 4.10 09
    {{0.1147, 0.6766, 0.3117, 0.0217, 0.0212},
     {0.1102, 0.6948, 0.3162, 0.0222, 0.0159},
     {0.1328, 0.7029, 0.2991, 0.0072, 0.0041},
     {0.1294, 0.6882, 0.2990, 0.0122, 0.0122},
     {0.1359, 0.6940, 0.2969, 0.0117, 0.0063},
     {0.1317, 0.6785, 0.2976, 0.0219, 0.0217}},  // 4.11 10
};

// Tables 4.12 (NARX) and 4.13 (LSTM): ✓ per target 1..10 at 50, 100, 200 steps, as printed.
constexpr bool kNarxSuccess[3][10] = {
    {1, 1, 1, 1, 1, 0, 1, 1, 0, 0}, {1, 1, 1, 1, 1, 1, 0, 1, 1, 1}, {1, 1, 1, 1, 1, 0, 0, 0, 0, 1}};
constexpr bool kLstmSuccess[3][10] = {
    {0, 0, 0, 0, 1, 1, 1, 1, 0, 0}, {0, 0, 0, 1, 1, 1, 1, 0, 1, 0}, {0, 0, 0, 0, 0, 1, 0, 0, 0, 0}};

bool valid_name(std::string_view n) {
  if (n.empty() || n.size() > 32) return false;
  return std::all_of(n.begin(), n.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-' || c == '.';
  });
}

std::string trim(std::string_view s) {
  std::size_t a = 0, b = s.size();
  while (a < b && (s[a] == ' ' || s[a] == '\t' || s[a] == '\r')) ++a;
  while (b > a && (s[b - 1] == ' ' || s[b - 1] == '\t' || s[b - 1] == '\r')) --b;
  return std::string(s.substr(a, b - a));
}

std::optional<double> number(const std::string& s) {
  if (s.empty()) return std::nullopt;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size()) return std::nullopt;
  return v;
}

}  // namespace

std::vector<ReachTarget> thesis_targets() {
  std::vector<ReachTarget> t;
  for (const auto& r : kTable41) t.push_back({r.name, r.xyz});
  return t;
}

std::vector<ReachTarget> parse_targets_csv(std::string_view text, const std::string& file) {
  std::vector<ReachTarget> out;
  std::set<std::string> names;
  bool first_data = true;
  int line_no = 0;
  std::size_t pos = 0;
  while (pos <= text.size()) {
    const std::size_t nl = text.find('\n', pos);
    const std::string line =
        trim(text.substr(pos, nl == std::string_view::npos ? std::string_view::npos : nl - pos));
    pos = nl == std::string_view::npos ? text.size() + 1 : nl + 1;
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> fields;
    std::stringstream ss(line);
    std::string f;
    while (std::getline(ss, f, ',')) fields.push_back(trim(f));
    if (!line.empty() && line.back() == ',') fields.push_back("");
    const bool header = first_data && fields.size() >= 2 && !number(fields[1]);
    first_data = false;
    if (header) continue;  // e.g. "name,x,y,z"
    auto where = [&](const char* field) { return fmt::format("{}:{}: {}", file, line_no, field); };
    if (fields.size() != 4)
      throw InputError(
          fmt::format("{}:{}: {} fields, expected 4 (name,x,y,z)", file, line_no, fields.size()));
    ReachTarget t;
    t.name = fields[0];
    if (!valid_name(t.name))
      throw InputError(where("name") + ": " + quote_user_text(t.name) +
                       " is not a target name (1-32 letters, digits, '_', '-', '.'; it names files)");
    if (!names.insert(t.name).second)
      throw InputError(where("name") + ": " + quote_user_text(t.name) + " appears twice");
    const char* axes[] = {"x", "y", "z"};
    for (std::size_t a = 0; a < 3; ++a) {
      const auto v = number(fields[a + 1]);
      if (!v) throw InputError(where(axes[a]) + ": " + quote_user_text(fields[a + 1]) + " is not a number");
      if (!std::isfinite(*v))
        throw InputError(where(axes[a]) + ": " + quote_user_text(fields[a + 1]) + " is not finite");
      if (std::abs(*v) > 10.0)
        throw InputError(where(axes[a]) + ": " + fmt::format("{:g}", *v) +
                         " m is not a point near the arm (metres, not mm?)");
      t.xyz[a] = *v;
    }
    out.push_back(std::move(t));
  }
  if (out.empty()) throw InputError(file + ": no target (rows: name,x,y,z in metres)");
  return out;
}

std::vector<ReachTarget> read_targets_csv(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path + ": cannot open the targets file");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_targets_csv(ss.str(), path);
}

std::vector<ReachTarget> default_throw_targets(const Vec3& setup) {
  // 0.2 .. 0.5 m ahead in equal steps, X alternating within 0.1 m of the setup palm (experiment.hpp).
  std::vector<ReachTarget> t;
  const double dx[] = {0.05, -0.05, 0.1, 0.0, 0.05};
  for (int i = 0; i < 5; ++i)
    t.push_back({fmt::format("T{}", i + 1), {setup[0] + dx[i], 0.0, setup[2] + 0.2 + 0.075 * i}});
  return t;
}

std::vector<int> parse_horizons(const std::string& text) {
  std::vector<int> h;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    item = trim(item);
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0')
      throw std::invalid_argument("--horizons: " + quote_user_text(item) +
                                  " is not a number of steps (e.g. 50,100,200)");
    if (v < 2 || v > 1000)
      throw std::invalid_argument("--horizons: " + std::to_string(v) + " is outside 2..1000 steps");
    if (std::find(h.begin(), h.end(), v) != h.end())
      throw std::invalid_argument("--horizons: " + std::to_string(v) + " appears twice");
    h.push_back(static_cast<int>(v));
  }
  if (h.empty()) throw std::invalid_argument("--horizons: no horizon (e.g. 50,100,200)");
  return h;
}

int thesis_number(const ReachTarget& target) {
  for (int i = 0; i < 10; ++i) {
    const auto& r = kTable41[i];
    if (target.name != r.name) continue;
    bool same = true;
    for (int a = 0; a < 3; ++a) same = same && std::abs(target.xyz[a] - r.xyz[a]) <= 0.5e-4;
    return same ? i + 1 : 0;
  }
  return 0;
}

std::optional<ThesisResult> thesis_result(std::string_view kind, const ReachTarget& target, int steps) {
  const int n = thesis_number(target);
  const int h = steps == 50 ? 0 : steps == 100 ? 1 : steps == 200 ? 2 : -1;
  const int m = kind == "narx" ? 0 : kind == "lstm" ? 1 : -1;
  if (n == 0 || h < 0 || m < 0) return std::nullopt;
  const Row& r = kTables[n - 1][2 * h + m];
  ThesisResult t;
  t.reached = {r.x, r.y, r.z};
  t.d_xyz = r.dxyz;
  t.d_yz = r.dyz;
  t.success = m == 0 ? kNarxSuccess[h][n - 1] : kLstmSuccess[h][n - 1];
  return t;
}

}  // namespace lancio::experiment
