#pragma once
// Decoding of SocketCAN error frames into a small value. Pure functions, no socket API. The class bits and
// the data-byte bits are the kernel's own: CAN_ERR_* of linux/can/error.h (and CAN_ERR_MASK of linux/can.h).
#include <linux/can.h>
#include <linux/can/error.h>

#include <cstdint>

#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"

namespace lancio::socketcan {

// The controller's fault-confinement state as far as one error frame tells it.
enum class ControllerState : std::uint8_t {
  unknown,        // the frame says nothing about the state
  error_active,   // back to error-active (CAN_ERR_CRTL_ACTIVE, or restarted)
  error_warning,  // an error counter reached 96
  error_passive,  // an error counter reached 128
  bus_off,        // TX error counter above 255: the controller is off the bus
};

// One decoded error frame. Plain value, no allocation.
struct ErrorFrame {
  std::uint32_t classes = 0;  // the CAN_ERR_* class bits, as received

  bool tx_timeout = false;
  bool lost_arbitration = false;
  std::uint8_t lost_arbitration_bit = 0;  // bit position, 0 = unspecified
  bool no_ack = false;
  bool bus_off = false;
  bool bus_error = false;
  bool restarted = false;

  // Controller problems (class CAN_ERR_CRTL, the CAN_ERR_CRTL_* bits of data[1]).
  bool rx_overflow = false;
  bool tx_overflow = false;
  bool rx_warning = false;
  bool tx_warning = false;
  bool rx_passive = false;
  bool tx_passive = false;
  bool back_to_active = false;

  // Protocol violation (class CAN_ERR_PROT): CAN_ERR_PROT_* type bits and CAN_ERR_PROT_LOC_* location.
  std::uint8_t protocol_type = 0;
  std::uint8_t protocol_location = 0;
  // Transceiver status (class CAN_ERR_TRX): CAN_ERR_TRX_*.
  std::uint8_t transceiver_status = 0;

  // Error counters (class CAN_ERR_CNT).
  bool has_counters = false;
  std::uint8_t tx_error_count = 0;
  std::uint8_t rx_error_count = 0;

  ControllerState state = ControllerState::unknown;

  // The lancio error this frame amounts to: bus_off for bus-off, bus_error for anything else, ok if the frame
  // only reports a recovery (restarted / back to error-active) and nothing bad.
  Errc errc() const;
};

// Real-time safe (pure, no allocation). Decodes an error frame as SocketCanBus::receive delivers it
// (RxMeta::error_frame set, Frame::id = the class bits without CAN_ERR_FLAG). Bits of the id outside
// CAN_ERR_MASK are ignored; a frame with len < 8 decodes the bytes it has and treats the rest as zero.
ErrorFrame decode_error_frame(const can::Frame& frame);

// A short fixed name of a controller state ("error-passive", ...), for logs.
const char* to_string(ControllerState state);

}  // namespace lancio::socketcan
