#pragma once
// A fixed-capacity single-producer single-consumer ring (lock-free, no allocation after construction).
// push() never blocks: a full ring drops the item and counts it. Used for telemetry records and for the
// --log-can frame log, from the real-time loop (producer) to a writer thread (consumer).
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <span>

namespace lancio::rt {

template <typename T, std::size_t Capacity>
class SpscRing {
  static_assert(Capacity >= 2 && (Capacity & (Capacity - 1)) == 0, "Capacity must be a power of two");

 public:
  static constexpr std::size_t capacity() { return Capacity; }

  // Producer. Copies item in; false (and one more drop counted) when the ring is full. Real-time safe.
  bool push(const T& item) {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_.load(std::memory_order_acquire) >= Capacity) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    items_[head & (Capacity - 1)] = item;
    head_.store(head + 1, std::memory_order_release);
    pushed_.fetch_add(1, std::memory_order_relaxed);
    return true;
  }

  // Consumer. Moves up to out.size() items out, oldest first; returns how many. Lock-free.
  std::size_t pop(std::span<T> out) {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    const std::size_t head = head_.load(std::memory_order_acquire);
    std::size_t n = head - tail;
    if (n > out.size()) n = out.size();
    for (std::size_t i = 0; i < n; ++i) out[i] = items_[(tail + i) & (Capacity - 1)];
    tail_.store(tail + n, std::memory_order_release);
    return n;
  }
  bool pop(T& out) { return pop(std::span<T>(&out, 1)) == 1; }

  // Either side. Approximate when the other side is active.
  std::size_t size() const {
    return head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire);
  }
  bool empty() const { return size() == 0; }
  std::uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }
  std::uint64_t pushed() const { return pushed_.load(std::memory_order_relaxed); }

 private:
  std::array<T, Capacity> items_{};
  alignas(64) std::atomic<std::size_t> head_{0};  // written by the producer
  alignas(64) std::atomic<std::size_t> tail_{0};  // written by the consumer
  std::atomic<std::uint64_t> dropped_{0};
  std::atomic<std::uint64_t> pushed_{0};
};

}  // namespace lancio::rt
