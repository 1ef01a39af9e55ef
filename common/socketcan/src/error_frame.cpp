#include "lancio/socketcan/error_frame.hpp"

namespace lancio::socketcan {

static_assert(CAN_ERR_DLC == 8);

ErrorFrame decode_error_frame(const can::Frame& frame) {
  ErrorFrame e;
  const std::uint32_t c = frame.id & CAN_ERR_MASK;
  e.classes = c;
  auto byte = [&frame](std::size_t i) -> std::uint8_t {
    return i < frame.len ? frame.data[i] : std::uint8_t{0};
  };

  e.tx_timeout = (c & CAN_ERR_TX_TIMEOUT) != 0;
  e.lost_arbitration = (c & CAN_ERR_LOSTARB) != 0;
  if (e.lost_arbitration) e.lost_arbitration_bit = byte(0);
  e.no_ack = (c & CAN_ERR_ACK) != 0;
  e.bus_off = (c & CAN_ERR_BUSOFF) != 0;
  e.bus_error = (c & CAN_ERR_BUSERROR) != 0;
  e.restarted = (c & CAN_ERR_RESTARTED) != 0;

  if ((c & CAN_ERR_CRTL) != 0) {
    const std::uint8_t d = byte(1);
    e.rx_overflow = (d & CAN_ERR_CRTL_RX_OVERFLOW) != 0;
    e.tx_overflow = (d & CAN_ERR_CRTL_TX_OVERFLOW) != 0;
    e.rx_warning = (d & CAN_ERR_CRTL_RX_WARNING) != 0;
    e.tx_warning = (d & CAN_ERR_CRTL_TX_WARNING) != 0;
    e.rx_passive = (d & CAN_ERR_CRTL_RX_PASSIVE) != 0;
    e.tx_passive = (d & CAN_ERR_CRTL_TX_PASSIVE) != 0;
    e.back_to_active = (d & CAN_ERR_CRTL_ACTIVE) != 0;
  }
  if ((c & CAN_ERR_PROT) != 0) {
    e.protocol_type = byte(2);
    e.protocol_location = byte(3);
  }
  if ((c & CAN_ERR_TRX) != 0) e.transceiver_status = byte(4);
  if ((c & CAN_ERR_CNT) != 0) {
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
    e.state = worst >= 128  ? ControllerState::error_passive
              : worst >= 96 ? ControllerState::error_warning
                            : ControllerState::error_active;
  }
  return e;
}

Errc ErrorFrame::errc() const {
  if (bus_off) return Errc::bus_off;
  const std::uint32_t bad = classes & ~(CAN_ERR_RESTARTED | CAN_ERR_CNT);
  const bool only_recovery =
      bad == 0 || (bad == CAN_ERR_CRTL && back_to_active && !rx_overflow && !tx_overflow && !rx_warning &&
                   !tx_warning && !rx_passive && !tx_passive);
  return only_recovery ? Errc::ok : Errc::bus_error;
}

const char* to_string(ControllerState state) {
  switch (state) {
    case ControllerState::unknown:
      return "unknown";
    case ControllerState::error_active:
      return "error-active";
    case ControllerState::error_warning:
      return "error-warning";
    case ControllerState::error_passive:
      return "error-passive";
    case ControllerState::bus_off:
      return "bus-off";
  }
  return "unknown";
}

}  // namespace lancio::socketcan
