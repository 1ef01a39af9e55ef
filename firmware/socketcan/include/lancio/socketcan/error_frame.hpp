#pragma once
// Decoding of SocketCAN error frames (linux/can/error.h) into a small value. Pure functions, no socket API,
// no Linux headers needed by the caller.
#include <cstdint>

#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"

namespace lancio::socketcan {

// Error classes: the bits of an error frame's id (Frame::id when RxMeta::error_frame is set).
// Mirrors of CAN_ERR_* in linux/can/error.h (checked against it at compile time in error_frame.cpp).
namespace err {
inline constexpr std::uint32_t tx_timeout = 0x001;   // TX timeout (by netdevice driver)
inline constexpr std::uint32_t lost_arb = 0x002;     // lost arbitration, data[0] = bit
inline constexpr std::uint32_t controller = 0x004;   // controller problems, data[1]
inline constexpr std::uint32_t protocol = 0x008;     // protocol violation, data[2] type, data[3] location
inline constexpr std::uint32_t transceiver = 0x010;  // transceiver status, data[4]
inline constexpr std::uint32_t no_ack = 0x020;       // received no ACK on transmission
inline constexpr std::uint32_t bus_off = 0x040;      // bus off
inline constexpr std::uint32_t bus_error = 0x080;    // bus error (may flood!)
inline constexpr std::uint32_t restarted = 0x100;    // controller restarted
inline constexpr std::uint32_t counters = 0x200;     // data[6] TX and data[7] RX error counters are valid
inline constexpr std::uint32_t all = 0x1FFFFFFF;     // CAN_ERR_MASK: every class

// data[1] bits (controller problems).
inline constexpr std::uint8_t ctrl_rx_overflow = 0x01;
inline constexpr std::uint8_t ctrl_tx_overflow = 0x02;
inline constexpr std::uint8_t ctrl_rx_warning = 0x04;
inline constexpr std::uint8_t ctrl_tx_warning = 0x08;
inline constexpr std::uint8_t ctrl_rx_passive = 0x10;
inline constexpr std::uint8_t ctrl_tx_passive = 0x20;
inline constexpr std::uint8_t ctrl_active = 0x40;  // recovered to error-active state
}  // namespace err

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
  std::uint32_t classes = 0;  // the err:: class bits, as received

  bool tx_timeout = false;
  bool lost_arbitration = false;
  std::uint8_t lost_arbitration_bit = 0;  // bit position, 0 = unspecified
  bool no_ack = false;
  bool bus_off = false;
  bool bus_error = false;
  bool restarted = false;

  // Controller problems (class err::controller).
  bool rx_overflow = false;
  bool tx_overflow = false;
  bool rx_warning = false;
  bool tx_warning = false;
  bool rx_passive = false;
  bool tx_passive = false;
  bool back_to_active = false;

  // Protocol violation (class err::protocol): CAN_ERR_PROT_* type bits and CAN_ERR_PROT_LOC_* location.
  std::uint8_t protocol_type = 0;
  std::uint8_t protocol_location = 0;
  // Transceiver status (class err::transceiver): CAN_ERR_TRX_*.
  std::uint8_t transceiver_status = 0;

  // Error counters (class err::counters).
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
// err::all are ignored; a frame with len < 8 decodes the bytes it has and treats the rest as zero.
ErrorFrame decode_error_frame(const can::Frame& frame);

// A short fixed name of a controller state ("error-passive", ...), for logs.
const char* to_string(ControllerState state);

}  // namespace lancio::socketcan
