// Error-frame decoding on handcrafted frames (pure function; no bus needed).
#include <gtest/gtest.h>
#include <linux/can.h>
#include <linux/can/error.h>

#include "lancio/socketcan/error_frame.hpp"

namespace {

using lancio::Errc;
using lancio::can::Frame;
using lancio::socketcan::ControllerState;
using lancio::socketcan::decode_error_frame;

Frame error_frame(std::uint32_t classes, std::array<std::uint8_t, 8> data = {}) {
  Frame f;
  f.id = classes;
  f.len = CAN_ERR_DLC;
  f.data = data;
  return f;
}

TEST(ErrorFrame, BusOff) {
  const auto e = decode_error_frame(error_frame(CAN_ERR_BUSOFF));
  EXPECT_TRUE(e.bus_off);
  EXPECT_EQ(e.state, ControllerState::bus_off);
  EXPECT_EQ(e.errc(), Errc::bus_off);
  EXPECT_STREQ(to_string(e.state), "bus-off");
}

TEST(ErrorFrame, ControllerPassiveAndWarningWithCounters) {
  // What the mcp251x / sja1000 drivers send when the TX error counter passes 127.
  const auto e = decode_error_frame(
      error_frame(CAN_ERR_CRTL | CAN_ERR_CNT,
                  {0, CAN_ERR_CRTL_TX_PASSIVE | CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 130, 97}));
  EXPECT_TRUE(e.tx_passive);
  EXPECT_TRUE(e.rx_warning);
  EXPECT_FALSE(e.rx_passive);
  EXPECT_FALSE(e.bus_off);
  EXPECT_TRUE(e.has_counters);
  EXPECT_EQ(e.tx_error_count, 130);
  EXPECT_EQ(e.rx_error_count, 97);
  EXPECT_EQ(e.state, ControllerState::error_passive);  // the worst state wins
  EXPECT_EQ(e.errc(), Errc::bus_error);
}

TEST(ErrorFrame, WarningOnly) {
  const auto e =
      decode_error_frame(error_frame(CAN_ERR_CRTL, {0, CAN_ERR_CRTL_TX_WARNING, 0, 0, 0, 0, 0, 0}));
  EXPECT_TRUE(e.tx_warning);
  EXPECT_EQ(e.state, ControllerState::error_warning);
}

TEST(ErrorFrame, OverflowIsAnErrorWithoutState) {
  const auto e =
      decode_error_frame(error_frame(CAN_ERR_CRTL, {0, CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0}));
  EXPECT_TRUE(e.rx_overflow);
  EXPECT_FALSE(e.tx_overflow);
  EXPECT_EQ(e.state, ControllerState::unknown);
  EXPECT_EQ(e.errc(), Errc::bus_error);
}

TEST(ErrorFrame, TxTimeoutAndNoAck) {
  const auto e = decode_error_frame(error_frame(CAN_ERR_TX_TIMEOUT | CAN_ERR_ACK));
  EXPECT_TRUE(e.tx_timeout);
  EXPECT_TRUE(e.no_ack);
  EXPECT_FALSE(e.bus_off);
  EXPECT_EQ(e.errc(), Errc::bus_error);
}

TEST(ErrorFrame, LostArbitrationBit) {
  const auto e = decode_error_frame(error_frame(CAN_ERR_LOSTARB, {12, 0, 0, 0, 0, 0, 0, 0}));
  EXPECT_TRUE(e.lost_arbitration);
  EXPECT_EQ(e.lost_arbitration_bit, 12);
}

TEST(ErrorFrame, ProtocolViolation) {
  const auto e = decode_error_frame(
      error_frame(CAN_ERR_PROT | CAN_ERR_BUSERROR,
                  {0, 0, CAN_ERR_PROT_FORM | CAN_ERR_PROT_TX, CAN_ERR_PROT_LOC_CRC_SEQ, 0, 0, 0, 0}));
  EXPECT_TRUE(e.bus_error);
  EXPECT_EQ(e.protocol_type, CAN_ERR_PROT_FORM | CAN_ERR_PROT_TX);
  EXPECT_EQ(e.protocol_location, CAN_ERR_PROT_LOC_CRC_SEQ);
  EXPECT_EQ(e.errc(), Errc::bus_error);
}

TEST(ErrorFrame, Transceiver) {
  const auto e =
      decode_error_frame(error_frame(CAN_ERR_TRX, {0, 0, 0, 0, CAN_ERR_TRX_CANH_SHORT_TO_GND, 0, 0, 0}));
  EXPECT_EQ(e.transceiver_status, CAN_ERR_TRX_CANH_SHORT_TO_GND);
}

TEST(ErrorFrame, RecoveryIsNotAnError) {
  const auto restarted = decode_error_frame(error_frame(CAN_ERR_RESTARTED));
  EXPECT_TRUE(restarted.restarted);
  EXPECT_EQ(restarted.state, ControllerState::error_active);
  EXPECT_EQ(restarted.errc(), Errc::ok);

  const auto active =
      decode_error_frame(error_frame(CAN_ERR_CRTL, {0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0}));
  EXPECT_TRUE(active.back_to_active);
  EXPECT_EQ(active.state, ControllerState::error_active);
  EXPECT_EQ(active.errc(), Errc::ok);
}

TEST(ErrorFrame, CountersOnlyUseIsoThresholds) {
  EXPECT_EQ(decode_error_frame(error_frame(CAN_ERR_CNT, {0, 0, 0, 0, 0, 0, 10, 0})).state,
            ControllerState::error_active);
  EXPECT_EQ(decode_error_frame(error_frame(CAN_ERR_CNT, {0, 0, 0, 0, 0, 0, 0, 96})).state,
            ControllerState::error_warning);
  EXPECT_EQ(decode_error_frame(error_frame(CAN_ERR_CNT, {0, 0, 0, 0, 0, 0, 128, 0})).state,
            ControllerState::error_passive);
}

TEST(ErrorFrame, ShortFrameReadsZeros) {
  Frame f = error_frame(CAN_ERR_CRTL | CAN_ERR_CNT, {0, CAN_ERR_CRTL_RX_PASSIVE, 0, 0, 0, 0, 200, 200});
  f.len = 2;  // counters (bytes 6, 7) are beyond len
  const auto e = decode_error_frame(f);
  EXPECT_TRUE(e.rx_passive);
  EXPECT_EQ(e.tx_error_count, 0);
  EXPECT_EQ(e.rx_error_count, 0);
}

TEST(ErrorFrame, FlagBitsAboveTheMaskAreIgnored) {
  const auto e = decode_error_frame(error_frame(CAN_ERR_FLAG | CAN_ERR_BUSOFF));
  EXPECT_EQ(e.classes, CAN_ERR_BUSOFF);
  EXPECT_TRUE(e.bus_off);
}

TEST(ErrorFrame, EmptyClassesDecodeToNothing) {
  const auto e = decode_error_frame(error_frame(0));
  EXPECT_EQ(e.state, ControllerState::unknown);
  EXPECT_EQ(e.errc(), Errc::ok);
}

}  // namespace
