// Proves common/lancio.dbc and the C++ protocol agree. A small DBC parser (BO_, SG_ with multiplexors, VAL_)
// reads the file; then every message lancio can encode is looked up in the DBC by id, its DLC is checked, and
// each signal is extracted per the DBC's start bit / length / byte order / sign / factor and compared with
// the value the C++ message holds, in the DBC's physical unit. Coverage runs both ways: every DBC message,
// multiplexer value, signal and value-table entry is exercised, and every C++ field has a DBC signal.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <istream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "lancio/common/protocol.hpp"
#include "test_messages.hpp"

#ifndef LANCIO_DBC_FILE
#error "LANCIO_DBC_FILE must name common/lancio.dbc"
#endif

namespace lancio::can {
namespace {

// ---- a small DBC parser ----------------------------------------------------------------------------------

struct DbcSignal {
  std::string name;
  bool is_multiplexer = false;  // "M"
  int mux_value = -1;           // "m<n>": active when the multiplexer equals n; -1: always active
  int start = 0, length = 0;
  bool little_endian = true;  // @1 Intel, @0 Motorola
  bool is_signed = false;
  double factor = 1, offset = 0, minimum = 0, maximum = 0;
  std::string unit;
  std::map<std::int64_t, std::string> values;  // VAL_
};

struct DbcMessage {
  std::uint32_t id = 0;
  std::string name;
  int dlc = 0;
  std::string transmitter;
  std::vector<DbcSignal> signals;

  const DbcSignal* multiplexer() const {
    for (const auto& s : signals)
      if (s.is_multiplexer) return &s;
    return nullptr;
  }
  DbcSignal* find(const std::string& n) {
    for (auto& s : signals)
      if (s.name == n) return &s;
    return nullptr;
  }
};

// Reads `"text"` (after optional spaces) from in; false if there is no quoted string.
bool read_quoted(std::istream& in, std::string& out) {
  in >> std::ws;
  if (in.get() != '"') return false;
  return static_cast<bool>(std::getline(in, out, '"'));
}

// " SG_ name [M|m<n>] : start|len@<0|1><+|-> (factor,offset) [min|max] "unit" receivers"
bool parse_signal(const std::string& line, DbcSignal& s) {
  const auto colon = line.find(':');
  if (colon == std::string::npos) return false;
  std::istringstream head(line.substr(0, colon));
  std::string tag, mux;
  head >> tag >> s.name >> mux;
  if (tag != "SG_" || s.name.empty()) return false;
  if (mux == "M") {
    s.is_multiplexer = true;
  } else if (!mux.empty()) {
    if (mux[0] != 'm' || mux.size() < 2 || mux.find_first_not_of("0123456789", 1) != std::string::npos)
      return false;
    s.mux_value = std::stoi(mux.substr(1));  // "m7M" (extended multiplexing) is rejected above
  }
  const std::string rest = line.substr(colon + 1);
  char order = 0, sign = 0;
  int used = 0;
  if (std::sscanf(rest.c_str(), " %d|%d@%c%c (%lf,%lf) [%lf|%lf]%n", &s.start, &s.length, &order, &sign,
                  &s.factor, &s.offset, &s.minimum, &s.maximum, &used) != 8)
    return false;
  if ((order != '0' && order != '1') || (sign != '+' && sign != '-')) return false;
  s.little_endian = order == '1';
  s.is_signed = sign == '-';
  std::istringstream tail(rest.substr(static_cast<std::size_t>(used)));
  return read_quoted(tail, s.unit);
}

std::map<std::uint32_t, DbcMessage> parse_dbc(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << "cannot open " << path;
  std::map<std::uint32_t, DbcMessage> msgs;
  DbcMessage* current = nullptr;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream words(line);
    std::string first;
    words >> first;
    // BO_ and VAL_ start a line; the NS_ section lists the same keywords indented.
    const bool top_level = !line.empty() && line[0] != ' ' && line[0] != '\t';
    if (!top_level && first != "SG_") first.clear();
    if (first == "BO_") {
      // "BO_ id name: dlc transmitter"
      DbcMessage msg;
      std::string name;
      words >> msg.id >> name;
      if (!name.empty() && name.back() == ':') {
        name.pop_back();
      } else {
        std::string c;
        words >> c;
        if (c != ":") ADD_FAILURE() << "line " << n << ": bad BO_: " << line;
      }
      msg.name = name;
      words >> msg.dlc >> msg.transmitter;
      if (!words) ADD_FAILURE() << "line " << n << ": bad BO_: " << line;
      EXPECT_EQ(msgs.count(msg.id), 0u) << "duplicate BO_ id " << msg.id;
      current = &(msgs[msg.id] = msg);
    } else if (first == "SG_") {
      DbcSignal s;
      if (!parse_signal(line, s) || current == nullptr) {
        ADD_FAILURE() << "line " << n << ": unparsed or misplaced SG_: " << line;
        continue;
      }
      EXPECT_EQ(current->find(s.name), nullptr) << "duplicate signal " << s.name << " in " << current->name;
      current->signals.push_back(s);
    } else if (first == "VAL_") {
      // "VAL_ id signal value "name" value "name" ... ;"
      std::uint32_t id = 0;
      std::string sig;
      words >> id >> sig;
      auto it = msgs.find(id);
      DbcSignal* s = it == msgs.end() ? nullptr : it->second.find(sig);
      if (s == nullptr) {
        ADD_FAILURE() << "line " << n << ": VAL_ for an unknown message or signal: " << line;
        continue;
      }
      std::int64_t v = 0;
      std::string name;
      while (words >> v && read_quoted(words, name)) s->values[v] = name;
    } else {
      current = nullptr;  // any other line ends the message's signal list
    }
  }
  return msgs;
}

// Absolute bit numbers (byte * 8 + bit) a signal covers, in order from its least significant bit.
std::vector<int> signal_bits(const DbcSignal& s) {
  std::vector<int> bits;
  if (s.little_endian) {
    for (int i = 0; i < s.length; ++i) bits.push_back(s.start + i);
  } else {
    // Motorola: start is the MSB; walk down within a byte, then to bit 7 of the next byte.
    int pos = s.start;
    for (int i = 0; i < s.length; ++i) {
      bits.push_back(pos);
      pos = (pos % 8 == 0) ? pos + 15 : pos - 1;
    }
    std::reverse(bits.begin(), bits.end());
  }
  return bits;
}

std::int64_t extract_raw(const DbcSignal& s, const Frame& f) {
  std::uint64_t raw = 0;
  const auto bits = signal_bits(s);
  for (std::size_t i = 0; i < bits.size(); ++i) {
    const int b = bits[i];
    if ((f.data[static_cast<std::size_t>(b / 8)] >> (b % 8)) & 1u) raw |= std::uint64_t{1} << i;
  }
  if (s.is_signed && s.length < 64 && (raw >> (s.length - 1)) & 1u) raw |= ~std::uint64_t{0} << s.length;
  return static_cast<std::int64_t>(raw);
}

void insert_raw(const DbcSignal& s, Frame& f, std::int64_t value) {
  const auto bits = signal_bits(s);
  const auto raw = static_cast<std::uint64_t>(value);
  for (std::size_t i = 0; i < bits.size(); ++i) {
    const int b = bits[i];
    auto& byte = f.data[static_cast<std::size_t>(b / 8)];
    const auto mask = static_cast<std::uint8_t>(1u << (b % 8));
    byte = static_cast<std::uint8_t>(((raw >> i) & 1u) ? (byte | mask) : (byte & ~mask));
  }
}

int end_byte(const DbcSignal& s) {
  const auto bits = signal_bits(s);
  return *std::max_element(bits.begin(), bits.end()) / 8 + 1;
}

// The signals of a message active for this frame: the unmultiplexed ones and those of the frame's mux value.
std::vector<const DbcSignal*> active_signals(const DbcMessage& msg, const Frame& f, std::int64_t* mux_out) {
  std::vector<const DbcSignal*> out;
  const DbcSignal* mux = msg.multiplexer();
  const std::int64_t mux_value = mux ? extract_raw(*mux, f) : -1;
  if (mux_out) *mux_out = mux_value;
  for (const auto& s : msg.signals) {
    if (s.mux_value < 0 || s.mux_value == mux_value) out.push_back(&s);
  }
  return out;
}

// ---- what the C++ side says each signal holds, in the DBC's physical units -------------------------------

template <class... Ts>
struct Overloaded : Ts... {
  using Ts::operator()...;
};

using Expected = std::map<std::string, double>;

double deg(double ticks) {
  return ticks / kTicksPerDegree;
}
double torque_physical(std::uint8_t board, std::uint8_t axis, std::int32_t raw) {
  // DBC torque is in Nm where TorqueMax is known (joints 0-7, boards 1-4), raw on the hand boards.
  return board <= 4 ? torque_from_raw(joint_of(board, axis), raw) : raw;
}

void polling_head(Expected& e, const Axis& a, Command c, const std::string& name) {
  e["cmd"] = static_cast<double>(c);
  e[name + "_axis"] = a.axis;
}

Expected expected_signals(const Message& msg) {
  Expected e;
  std::visit(Overloaded{
                 [&](const GetControlMode& m) {
                   polling_head(e, m.to, Command::get_control_mode, "GET_CONTROL_MODE");
                 },
                 [&](const SetControlMode& m) {
                   polling_head(e, m.to, Command::set_control_mode, "SET_CONTROL_MODE");
                   e["SET_CONTROL_MODE_mode"] = static_cast<double>(m.mode);
                 },
                 [&](const GetEncoderPosition& m) {
                   polling_head(e, m.to, Command::get_encoder_position, "GET_ENCODER_POSITION");
                 },
                 [&](const PositionMove& m) {
                   polling_head(e, m.to, Command::position_move, "POSITION_MOVE");
                   e["POSITION_MOVE_position"] = ticks_to_degrees(m.position);
                   e["POSITION_MOVE_speed"] = position_move_speed_from_raw(m.velocity);
                 },
                 [&](const VelocityMove& m) {
                   polling_head(e, m.to, Command::velocity_move, "VELOCITY_MOVE");
                   e["VELOCITY_MOVE_velocity"] = deg(velocity_move_from_raw(m.velocity));
                   e["VELOCITY_MOVE_acceleration"] = deg(acceleration_move_from_raw(m.acceleration));
                 },
                 [&](const SetDesiredTorque& m) {
                   polling_head(e, m.to, Command::set_desired_torque, "SET_DESIRED_TORQUE");
                   e["SET_DESIRED_TORQUE_torque"] = torque_physical(m.to.board, m.to.axis, m.torque);
                 },
                 [&](const StopTrajectory& m) {
                   polling_head(e, m.to, Command::stop_trajectory, "STOP_TRAJECTORY");
                 },
                 [&](const SetMinPosition& m) {
                   polling_head(e, m.to, Command::set_min_position, "SET_MIN_POSITION");
                   e["SET_MIN_POSITION_position"] = ticks_to_degrees(m.position);
                 },
                 [&](const SetMaxPosition& m) {
                   polling_head(e, m.to, Command::set_max_position, "SET_MAX_POSITION");
                   e["SET_MAX_POSITION_position"] = ticks_to_degrees(m.position);
                 },
                 [&](const SetMaxVelocity& m) {
                   polling_head(e, m.to, Command::set_max_velocity, "SET_MAX_VELOCITY");
                   e["SET_MAX_VELOCITY_velocity"] = m.deg_per_s;
                 },
                 [&](const SetBcastPolicy& m) {
                   polling_head(e, m.to, Command::set_bcast_policy, "SET_BCAST_POLICY");
                   e["SET_BCAST_POLICY_mask"] = m.mask;
                 },
                 [&](const SetVelTimeout& m) {
                   polling_head(e, m.to, Command::set_vel_timeout, "SET_VEL_TIMEOUT");
                   e["SET_VEL_TIMEOUT_timeout"] = m.ms;
                 },
                 [&](const ControlModeReply& m) {
                   polling_head(e, m.from, Command::get_control_mode, "GET_CONTROL_MODE");
                   e["GET_CONTROL_MODE_mode"] = static_cast<double>(m.mode);
                 },
                 [&](const EncoderPositionReply& m) {
                   polling_head(e, m.from, Command::get_encoder_position, "GET_ENCODER_POSITION");
                   e["GET_ENCODER_POSITION_position"] = ticks_to_degrees(m.position);
                   e["GET_ENCODER_POSITION_speed"] = m.speed;
                 },
                 [&](const PositionFrame& m) {
                   e["position0"] = ticks_to_degrees(m.position[0]);
                   e["position1"] = ticks_to_degrees(m.position[1]);
                 },
                 [&](const StatusFrame& m) {
                   for (int a = 0; a < 2; ++a) {
                     e["fault" + std::to_string(a)] = m.axis[a].fault;
                     e["mode" + std::to_string(a)] = static_cast<double>(m.axis[a].mode);
                   }
                   e["can_status"] = m.can_status;
                   e["overflow"] = m.overflow;
                   e["tx_errors"] = m.tx_errors;
                   e["rx_errors"] = m.rx_errors;
                 },
                 [&](const VelocityFrame& m) {
                   for (int a = 0; a < 2; ++a) {
                     e["velocity" + std::to_string(a)] = deg(velocity_feedback_from_raw(m.velocity[a]));
                     e["acceleration" + std::to_string(a)] = m.acceleration[a];
                   }
                 },
                 [&](const TorqueFrame& m) {
                   for (std::uint8_t a = 0; a < 2; ++a)
                     e["torque" + std::to_string(a)] = torque_physical(m.board, a, m.torque[a]);
                 },
                 [&](const PalmFrame& m) {
                   e["x"] = palm_metres(m.x);
                   e["y"] = palm_metres(m.y);
                   e["z"] = palm_metres(m.z);
                   e["seq"] = m.seq;
                 },
                 [&](const TickFrame& m) {
                   e["tick"] = m.tick;
                   e["dt_us"] = m.dt_us;
                 },
                 [&](const TickDoneFrame& m) { e["tick"] = m.tick; },
                 [&](const SimResetFrame& m) { e["variant"] = m.variant; },
                 [&](const BallFrame& m) {
                   e["x"] = palm_metres(m.x);
                   e["y"] = palm_metres(m.y);
                   e["z"] = palm_metres(m.z);
                   e["state"] = static_cast<double>(m.state);
                 },
                 [&](const TruthFrame& m) {
                   e["x"] = palm_metres(m.x);
                   e["y"] = palm_metres(m.y);
                   e["z"] = palm_metres(m.z);
                 },
                 [&](const BoardInfoRequest&) { e["command"] = kBootBoardInfo; },
                 [&](const PingRequest&) { e["command"] = kBootPing; },
                 [&](const BoardInfoReply& m) {
                   e["command"] = kBootBoardInfo;
                   e["BOARD_INFO_type"] = static_cast<double>(m.type);
                   e["BOARD_INFO_fw_major"] = m.fw_major;
                   e["BOARD_INFO_fw_minor"] = m.fw_minor;
                   e["BOARD_INFO_build"] = m.build;
                 },
                 [&](const PingReply&) { e["command"] = kBootPing; },
             },
             msg);
  return e;
}

// Puts a message on a given board and axis (for the sweep over every board's DBC messages).
Message at(Message msg, std::uint8_t board, std::uint8_t axis) {
  std::visit(
      [&](auto& m) {
        if constexpr (requires { m.to; }) m.to = {board, axis};
        if constexpr (requires { m.from; }) m.from = {board, axis};
        if constexpr (requires { m.board; }) m.board = board;
      },
      msg);
  return msg;
}

std::vector<Message> samples() {
  std::vector<Message> out;
  test::Gen gen(2024);
  for (std::size_t i = 0; i < test::kAlternatives; ++i) {
    for (std::uint8_t b = kFirstBoard; b <= kLastBoard; ++b) {
      for (std::uint8_t a = 0; a < 2; ++a) {
        for (int rep = 0; rep < 12; ++rep) out.push_back(at(gen.message(i), b, a));
      }
    }
  }
  return out;
}

class Dbc : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { dbc_ = new std::map<std::uint32_t, DbcMessage>(parse_dbc(LANCIO_DBC_FILE)); }
  static void TearDownTestSuite() {
    delete dbc_;
    dbc_ = nullptr;
  }
  static std::map<std::uint32_t, DbcMessage>* dbc_;
};
std::map<std::uint32_t, DbcMessage>* Dbc::dbc_ = nullptr;

// ---- the DBC on its own ---------------------------------------------------------------------------------

TEST_F(Dbc, IsWellFormed) {
  ASSERT_GT(dbc_->size(), 60u) << "8 boards x (2 polling + 4 periodic + 2 bootloader) + 5 others";
  std::set<std::string> names;
  for (const auto& [id, msg] : *dbc_) {
    EXPECT_LT(id, 0x800u) << msg.name << ": lancio uses 11-bit ids only";
    EXPECT_TRUE(names.insert(msg.name).second) << "duplicate message name " << msg.name;
    EXPECT_GE(msg.dlc, 1);
    EXPECT_LE(msg.dlc, 8);
    EXPECT_FALSE(msg.signals.empty()) << msg.name;
    int muxes = 0;
    for (const auto& s : msg.signals) {
      muxes += s.is_multiplexer ? 1 : 0;
      EXPECT_GT(s.length, 0);
      for (int b : signal_bits(s))
        EXPECT_LT(b, msg.dlc * 8) << msg.name << "." << s.name << " outside the DLC";
      // The declared range is the wire type's range in physical units.
      const double lo = s.is_signed ? -std::ldexp(1.0, s.length - 1) : 0.0;
      const double hi = s.is_signed ? std::ldexp(1.0, s.length - 1) - 1 : std::ldexp(1.0, s.length) - 1;
      EXPECT_NEAR(s.minimum, lo * s.factor + s.offset, 1e-9 * std::max(1.0, std::abs(s.minimum))) << s.name;
      EXPECT_NEAR(s.maximum, hi * s.factor + s.offset, 1e-9 * std::max(1.0, std::abs(s.maximum))) << s.name;
    }
    EXPECT_LE(muxes, 1) << msg.name;
    if (muxes == 0) {
      for (const auto& s : msg.signals)
        EXPECT_LT(s.mux_value, 0) << msg.name << "." << s.name << " needs an M";
    }
    // No two signals active together share a bit.
    std::set<int> mux_values{-1};
    for (const auto& s : msg.signals) mux_values.insert(s.mux_value);
    for (int mv : mux_values) {
      std::set<int> used;
      for (const auto& s : msg.signals) {
        if (s.mux_value >= 0 && s.mux_value != mv) continue;
        for (int b : signal_bits(s))
          EXPECT_TRUE(used.insert(b).second) << msg.name << "." << s.name << " overlaps";
      }
    }
  }
}

TEST(DbcParser, ExtractsBothByteOrdersAndSigns) {
  Frame f;
  f.len = 8;
  f.data = {0x34, 0x12, 0xFE, 0xFF, 0x80, 0x00, 0x00, 0x00};
  DbcSignal s;
  s.start = 0;
  s.length = 16;
  EXPECT_EQ(extract_raw(s, f), 0x1234);
  s.start = 16;
  s.is_signed = true;
  EXPECT_EQ(extract_raw(s, f), -2);
  s.start = 7;
  s.length = 1;
  s.is_signed = false;
  EXPECT_EQ(extract_raw(s, f), 0);
  // Motorola: start bit 7 (MSB of byte 0), 16 bits -> bytes 0..1 big-endian = 0x3412.
  DbcSignal m;
  m.little_endian = false;
  m.start = 7;
  m.length = 16;
  EXPECT_EQ(extract_raw(m, f), 0x3412);
  Frame g;
  insert_raw(m, g, 0xBEEF);
  EXPECT_EQ(g.data[0], 0xBE);
  EXPECT_EQ(g.data[1], 0xEF);
}

// ---- the DBC against encode()
// ------------------------------------------------------------------------------

TEST_F(Dbc, AgreesWithEncodeForEveryMessageAndSignal) {
  std::set<std::uint32_t> ids_seen;
  std::set<std::pair<std::uint32_t, std::int64_t>> mux_seen;
  std::set<std::pair<std::uint32_t, std::string>> signals_seen;
  std::map<std::uint32_t, int> max_len;
  for (const Message& m : samples()) {
    const Frame f = encode(m);
    SCOPED_TRACE(::testing::Message() << "alternative " << m.index() << " id 0x" << std::hex << f.id);
    const auto it = dbc_->find(f.id);
    ASSERT_NE(it, dbc_->end()) << "encode() produced an id the DBC does not describe";
    const DbcMessage& msg = it->second;
    ids_seen.insert(f.id);
    max_len[f.id] = std::max(max_len[f.id], static_cast<int>(f.len));

    std::int64_t mux = -1;
    const auto active = active_signals(msg, f, &mux);
    if (const DbcSignal* ms = msg.multiplexer()) {
      mux_seen.insert({f.id, mux});
      EXPECT_EQ(ms->values.count(mux), 1u) << msg.name << ": mux value " << mux << " has no VAL_ name";
      // A multiplexed frame is as long as its active signals reach.
      int reach = 0;
      for (const auto* s : active) reach = std::max(reach, end_byte(*s));
      EXPECT_EQ(f.len, reach) << msg.name << " mux " << mux;
    } else {
      EXPECT_EQ(f.len, msg.dlc) << msg.name;
    }

    Expected want = expected_signals(m);
    for (const auto* s : active) {
      signals_seen.insert({f.id, s->name});
      const auto w = want.find(s->name);
      ASSERT_NE(w, want.end()) << msg.name << "." << s->name << " has no C++ counterpart";
      const std::int64_t raw = extract_raw(*s, f);
      const double physical = static_cast<double>(raw) * s->factor + s->offset;
      EXPECT_NEAR(physical, w->second, 1e-9 * std::max(1.0, std::abs(w->second)))
          << msg.name << "." << s->name << " raw " << raw;
      if (!s->values.empty()) {
        EXPECT_EQ(s->values.count(raw), 1u)
            << msg.name << "." << s->name << ": " << raw << " has no VAL_ name";
      }
      want.erase(w);
    }
    for (const auto& [name, value] : want)
      ADD_FAILURE() << msg.name << ": C++ field " << name << " not in the DBC";
  }

  // Every DBC message, multiplexer value, and signal was produced by encode().
  for (const auto& [id, msg] : *dbc_) {
    EXPECT_EQ(ids_seen.count(id), 1u) << msg.name << " is in the DBC but encode() never produces it";
    if (const DbcSignal* ms = msg.multiplexer()) {
      for (const auto& [v, name] : ms->values)
        EXPECT_EQ(mux_seen.count({id, v}), 1u) << msg.name << ": mux " << name << " never produced";
      EXPECT_EQ(msg.dlc, max_len[id]) << msg.name << ": DLC is the longest of its multiplexed frames";
    }
    for (const auto& s : msg.signals)
      EXPECT_EQ(signals_seen.count({id, s.name}), 1u) << msg.name << "." << s.name << " never active";
  }
}

TEST_F(Dbc, EveryValueTableEntryIsAcceptedByDecode) {
  // A VAL_ name the C++ decoder would reject would mislead a bus reader: put each entry into a frame of its
  // message (taken from the samples, with the signal active) and decode it.
  std::map<std::pair<std::uint32_t, std::string>, Frame> carrier;
  for (const Message& m : samples()) {
    const Frame f = encode(m);
    const auto it = dbc_->find(f.id);
    if (it == dbc_->end()) continue;
    for (const auto* s : active_signals(it->second, f, nullptr)) carrier.emplace(std::pair{f.id, s->name}, f);
  }
  int checked = 0;
  for (const auto& [id, msg] : *dbc_) {
    for (const auto& s : msg.signals) {
      if (s.values.empty() || s.is_multiplexer) continue;
      const auto c = carrier.find({id, s.name});
      ASSERT_NE(c, carrier.end()) << msg.name << "." << s.name;
      for (const auto& [v, name] : s.values) {
        Frame f = c->second;
        insert_raw(s, f, v);
        const auto d = decode(f);
        EXPECT_TRUE(d.ok()) << msg.name << "." << s.name << " = " << name << ": " << to_string(d.error());
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 100);
}

TEST_F(Dbc, UnitsAndFactorsAreTheDesignOnes) {
  // Spot checks of what a cantools / Wireshark user reads, independent of the C++ conversions.
  DbcMessage& poll = dbc_->at(0x001);
  EXPECT_DOUBLE_EQ(poll.find("POSITION_MOVE_position")->factor, 360.0 / 65536.0);
  EXPECT_EQ(poll.find("POSITION_MOVE_position")->unit, "deg");
  EXPECT_DOUBLE_EQ(poll.find("POSITION_MOVE_speed")->factor, 0.1);
  EXPECT_DOUBLE_EQ(poll.find("SET_DESIRED_TORQUE_torque")->factor, 8.0 / 32768.0);
  EXPECT_DOUBLE_EQ(dbc_->at(0x003).find("SET_DESIRED_TORQUE_torque")->factor, 2.0 / 32768.0);
  EXPECT_EQ(poll.find("SET_VEL_TIMEOUT_timeout")->unit, "ms");
  DbcMessage& palm = dbc_->at(0x3E1);
  EXPECT_DOUBLE_EQ(palm.find("y")->factor, 0.0001);
  EXPECT_EQ(palm.find("y")->unit, "m");
  EXPECT_EQ(dbc_->at(0x131).find("position0")->unit, "deg");
  EXPECT_EQ(dbc_->at(0x6F3).find("state")->values.at(1), "flying");
}

}  // namespace
}  // namespace lancio::can
