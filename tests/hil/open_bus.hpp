#pragma once
// Shared by the HIL tests and hil_bench.
#include <memory>
#include <string>
#include <type_traits>

#include "lancio/hil/client.hpp"
#include "lancio/socketcan/socketcan_bus.hpp"

// Opens the SocketCAN bus whatever lancio::socketcan's open() returns (the bus, or a pointer to it).
template <typename SocketBus = lancio::socketcan::SocketCanBus>
std::unique_ptr<lancio::can::Bus> open_socketcan(const std::string& iface) {
  auto opened = SocketBus::open(iface);
  if (!opened.ok()) {
    throw lancio::hil::HilError("cannot open CAN interface " + iface + ": " +
                                std::string(lancio::to_string(opened.error())) + " (run it through hil/with-vcan)");
  }
  using T = std::decay_t<decltype(opened.value())>;
  if constexpr (std::is_base_of_v<lancio::can::Bus, T>) {
    return std::make_unique<T>(std::move(opened.value()));
  } else {
    return std::unique_ptr<lancio::can::Bus>(std::move(opened.value()));
  }
}
