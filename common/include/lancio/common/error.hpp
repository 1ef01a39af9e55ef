#pragma once
// One documented error enum for lancio, and a tiny Result<T> (std::expected is C++23). No allocation.
#include <cstdint>
#include <string_view>
#include <utility>

namespace lancio {

enum class Errc : std::uint8_t {
  ok = 0,
  would_block,        // nothing to read / the socket's queue is full right now
  interface_missing,  // the named CAN interface does not exist
  interface_down,     // the interface exists but is not up
  bus_error,          // the driver reported an error (errno kept by the caller if needed)
  bus_off,            // the controller went bus-off
  bad_length,         // a frame's DLC does not match its message
  bad_address,        // a frame addressed to a board / axis that does not exist
  unknown_command,    // a polling command id lancio does not know
  unknown_message,    // an id whose class / type lancio does not know
  out_of_range,       // a value does not fit its wire field or its physical bounds
  timeout,            // a reply did not arrive in time
  invalid_argument,   // a caller-side error (bad flag, bad config value)
};

// A short, stable, human-readable name for an error code (for logs and messages).
constexpr std::string_view to_string(Errc e) {
  switch (e) {
    case Errc::ok:
      return "ok";
    case Errc::would_block:
      return "would block";
    case Errc::interface_missing:
      return "CAN interface does not exist";
    case Errc::interface_down:
      return "CAN interface is down";
    case Errc::bus_error:
      return "CAN bus error";
    case Errc::bus_off:
      return "CAN bus-off";
    case Errc::bad_length:
      return "frame length does not match the message";
    case Errc::bad_address:
      return "no such board or axis";
    case Errc::unknown_command:
      return "unknown polling command";
    case Errc::unknown_message:
      return "unknown message id";
    case Errc::out_of_range:
      return "value out of range";
    case Errc::timeout:
      return "timed out";
    case Errc::invalid_argument:
      return "invalid argument";
  }
  return "unknown error";
}

// Either a value or an error code. Real-time safe (no allocation, no exceptions).
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)), error_(Errc::ok) {}  // NOLINT: implicit by design
  Result(Errc error) : value_{}, error_(error) {}                  // NOLINT: implicit by design
  bool ok() const { return error_ == Errc::ok; }
  explicit operator bool() const { return ok(); }
  Errc error() const { return error_; }
  const T& value() const& { return value_; }
  T& value() & { return value_; }
  const T& operator*() const { return value_; }
  const T* operator->() const { return &value_; }

 private:
  T value_;
  Errc error_;
};

// Status: a Result with no value.
class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(Errc error) : error_(error) {}  // NOLINT: implicit by design
  bool ok() const { return error_ == Errc::ok; }
  explicit operator bool() const { return ok(); }
  Errc error() const { return error_; }

 private:
  Errc error_ = Errc::ok;
};

}  // namespace lancio
