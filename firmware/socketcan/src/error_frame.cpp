#include "lancio/socketcan/error_frame.hpp"

#include <linux/can.h>
#include <linux/can/error.h>

namespace lancio::socketcan {

static_assert(err::tx_timeout == CAN_ERR_TX_TIMEOUT);
static_assert(err::lost_arb == CAN_ERR_LOSTARB);
static_assert(err::controller == CAN_ERR_CRTL);
static_assert(err::protocol == CAN_ERR_PROT);
static_assert(err::transceiver == CAN_ERR_TRX);
static_assert(err::no_ack == CAN_ERR_ACK);
static_assert(err::bus_off == CAN_ERR_BUSOFF);
static_assert(err::bus_error == CAN_ERR_BUSERROR);
static_assert(err::restarted == CAN_ERR_RESTARTED);
static_assert(err::counters == CAN_ERR_CNT);
static_assert(err::all == CAN_ERR_MASK);
static_assert(err::ctrl_rx_overflow == CAN_ERR_CRTL_RX_OVERFLOW);
static_assert(err::ctrl_tx_overflow == CAN_ERR_CRTL_TX_OVERFLOW);
static_assert(err::ctrl_rx_warning == CAN_ERR_CRTL_RX_WARNING);
static_assert(err::ctrl_tx_warning == CAN_ERR_CRTL_TX_WARNING);
static_assert(err::ctrl_rx_passive == CAN_ERR_CRTL_RX_PASSIVE);
static_assert(err::ctrl_tx_passive == CAN_ERR_CRTL_TX_PASSIVE);
static_assert(err::ctrl_active == CAN_ERR_CRTL_ACTIVE);
static_assert(CAN_ERR_DLC == 8);

ErrorFrame decode_error_frame(const can::Frame& frame) {
  ErrorFrame e;
  const std::uint32_t c = frame.id & err::all;
  e.classes = c;
  auto byte = [&frame](std::size_t i) -> std::uint8_t { return i < frame.len ? frame.data[i] : std::uint8_t{0}; };

  e.tx_timeout = (c & err::tx_timeout) != 0;
  e.lost_arbitration = (c & err::lost_arb) != 0;
  if (e.lost_arbitration) e.lost_arbitration_bit = byte(0);
  e.no_ack = (c & err::no_ack) != 0;
  e.bus_off = (c & err::bus_off) != 0;
  e.bus_error = (c & err::bus_error) != 0;
  e.restarted = (c & err::restarted) != 0;

  if ((c & err::controller) != 0) {
    const std::uint8_t d = byte(1);
    e.rx_overflow = (d & err::ctrl_rx_overflow) != 0;
    e.tx_overflow = (d & err::ctrl_tx_overflow) != 0;
    e.rx_warning = (d & err::ctrl_rx_warning) != 0;
    e.tx_warning = (d & err::ctrl_tx_warning) != 0;
    e.rx_passive = (d & err::ctrl_rx_passive) != 0;
    e.tx_passive = (d & err::ctrl_tx_passive) != 0;
    e.back_to_active = (d & err::ctrl_active) != 0;
  }
  if ((c & err::protocol) != 0) {
    e.protocol_type = byte(2);
    e.protocol_location = byte(3);
  }
  if ((c & err::transceiver) != 0) e.transceiver_status = byte(4);
  if ((c & err::counters) != 0) {
    e.has_counters = true;
    e.tx_error_count = byte(6);
    e.rx_error_count = byte(7);
  }

  // The worst state the frame reports wins.
  if (e.bus_off) {
    e.state = ControllerState::bus_off;
  } else if (e.rx_passive || e.tx_passive) {
    e.state = ControllerState::error_passive;
  } else if (e.rx_warning || e.tx_warning) {
    e.state = ControllerState::error_warning;
  } else if (e.back_to_active || e.restarted) {
    e.state = ControllerState::error_active;
  } else if (e.has_counters) {
    // The ISO 11898-1 thresholds, when only the counters are given.
    const unsigned worst = e.tx_error_count > e.rx_error_count ? e.tx_error_count : e.rx_error_count;
    e.state = worst >= 128 ? ControllerState::error_passive
              : worst >= 96 ? ControllerState::error_warning
                            : ControllerState::error_active;
  }
  return e;
}

Errc ErrorFrame::errc() const {
  if (bus_off) return Errc::bus_off;
  const std::uint32_t bad = classes & ~(err::restarted | err::counters);
  const bool only_recovery =
      bad == 0 || (bad == err::controller && back_to_active && !rx_overflow && !tx_overflow && !rx_warning &&
                   !tx_warning && !rx_passive && !tx_passive);
  return only_recovery ? Errc::ok : Errc::bus_error;
}

const char* to_string(ControllerState state) {
  switch (state) {
    case ControllerState::unknown: return "unknown";
    case ControllerState::error_active: return "error-active";
    case ControllerState::error_warning: return "error-warning";
    case ControllerState::error_passive: return "error-passive";
    case ControllerState::bus_off: return "bus-off";
  }
  return "unknown";
}

}  // namespace lancio::socketcan
