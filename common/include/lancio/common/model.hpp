#pragma once
// The model format (docs/design.md "Model file (LNCM)"): a learned forward model commands -> palm position,
// NARX or LSTM, as the host trains it and lancio-rt runs it. Versioned, little-endian binary ("LNCM"), CRC-32
// checked, size-bounded. Parsing and checking never allocate and report the first field that is wrong; a
// failed parse leaves the output model untouched. The inference kernels are in inference.hpp.
//
// Byte layout (all little-endian):
//   0  magic "LNCM"          4  version u16 (1 or 2)   6  kind u8 (1 narx, 2 lstm)   7  flags u8 (v1: 0)
//   8  inputs u16 (7)        10 outputs u16 (3)        12 hidden u16
//   14 output_delays u16 (NARX ny in 1..8, or 0 with the command integral; LSTM 0)
//   16 input_delays u16 (NARX nu in 1..8, LSTM 0)
//   18 reserved u16 (0)      20 dt_us u32 (model step) 24 weight_count u32 (must match the dimensions)
//   28 normalisation f64: input_offset[7], input_scale[7], output_offset[3], output_scale[3]
//   (flags & kFlagCommandIntegral) integral_offset[7], integral_scale[7]
//   then the weights f64 [weight_count] in the layout below, then the CRC-32 (u32) of every byte before it.
//   Version 2 only, optional: an attachment after that CRC: magic "LNCX" | length u32 | bytes | CRC-32 u32 of
//   (length, bytes). The attachment is host metadata (UTF-8 JSON by convention: e.g. a throw calibration
//   learned for this model); lancio-rt checks and skips it, and it is not part of the fingerprint, so
//   calibrating a model keeps its identity.
// A model is written as version 1 when it uses no version-2 feature (no flag, no attachment), so controllers
// that only read version 1 keep reading it, and its fingerprint is unchanged.
//
// Normalisation: x_n = (x - offset) / scale per channel (scale > 0), for commands on the way in and for the
// palm on the way out (y = y_n * scale + offset) and on the way back in (NARX feedback).
//
// Command integral (flag kFlagCommandIntegral, NARX or LSTM): seven more inputs s(t) = sum_{i=0..t} u(i) *
// dt, the commands integrated since the plan start (deg for velocity joints: the commanded joint displacement
// from the setup posture). With them the network knows where the arm is, not only where the palm is: the palm
// alone (3 values) does not tell the 7-joint posture, and so not how a command will move the palm once the
// arm has left the neighbourhood of the setup posture (throws do). With it a NARX may have no output delay at
// all (ny = 0): the palm is then a function of where the commands put the arm and of their recent history
// only, and no prediction error is fed back and accumulated over a long plan. An LSTM with it takes the 14
// inputs [u(t), s(t)] (normalised) at every step: it no longer has to integrate the velocity commands in its
// cell state to know where the arm is (measured on `make demo`'s babbling: held-out free-run error at 1 s
// 17.9 mm without it, see docs/performance.md "LSTM").
//
// Weight layout (f64, matrices row-major, i.e. PyTorch's tensor memory order):
//   NARX: W1 (hidden x R), b1 (hidden), W2 (3 x hidden), b2 (3), with R = 3*ny + 7*nu (+ 7 with the command
//         integral) regressors in the order
//         [y(t) xyz, y(t-1) xyz, ..., y(t-ny+1) xyz, u(t) 7, u(t-1) 7, ..., u(t-nu+1) 7, s(t) 7]
//         (normalised); y(t+1) = W2 tanh(W1 r + b1) + b2.
//   LSTM: W_ih (4*hidden x I), I = 7 (14 with the command integral: u(t) then s(t)), W_hh (4*hidden x
//   hidden), b (4*hidden), W_out (3 x hidden), b_out (3).
//         Gate blocks in PyTorch (and Keras) order: input i, forget f, cell candidate g, output o.
//         From PyTorch nn.LSTM: W_ih = weight_ih_l0, W_hh = weight_hh_l0, b = bias_ih_l0 + bias_hh_l0;
//         from Keras LSTM: W_ih = kernel^T, W_hh = recurrent_kernel^T, b = bias. Head: nn.Linear(hidden, 3).
#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "lancio/common/robot.hpp"

namespace lancio::model {

inline constexpr int kInputs = robot::kArmJoints;  // commands: the 7 arm joints (deg/s or Nm)
inline constexpr int kOutputs = 3;                 // palm position xyz (m, world frame)
inline constexpr int kMaxNarxHidden = 64;
inline constexpr int kMaxLstmHidden = 128;
inline constexpr int kMaxDelays = 8;  // NARX output and input delays
inline constexpr int kMaxNarxRegressors = kOutputs * kMaxDelays + kInputs * kMaxDelays;
inline constexpr std::uint16_t kVersion = 2;                // the newest version this code reads and writes
inline constexpr std::uint8_t kFlagCommandIntegral = 0x01;  // the command-integral inputs (NARX, LSTM)
inline constexpr std::size_t kMaxAttachmentBytes = 64 * 1024;
inline constexpr std::array<char, 4> kAttachmentMagic = {'L', 'N', 'C', 'X'};
inline constexpr std::array<char, 4> kMagic = {'L', 'N', 'C', 'M'};
inline constexpr std::size_t kHeaderBytes = 28;
inline constexpr std::size_t kNormBytes = 2 * (kInputs + kOutputs) * 8;
inline constexpr std::size_t kIntegralNormBytes = 2 * kInputs * 8;

enum class Kind : std::uint8_t { narx = 1, lstm = 2 };

// Offsets (in doubles, into Model::weights) and sizes of a NARX model's parameters.
struct NarxLayout {
  int hidden = 0, regressors = 0;
  std::size_t w1 = 0, b1 = 0, w2 = 0, b2 = 0, count = 0;
};
constexpr NarxLayout narx_layout(int hidden, int output_delays, int input_delays,
                                 bool command_integral = false) {
  NarxLayout l;
  l.hidden = hidden;
  l.regressors = kOutputs * output_delays + kInputs * input_delays + (command_integral ? kInputs : 0);
  const auto h = static_cast<std::size_t>(hidden);
  l.w1 = 0;
  l.b1 = l.w1 + h * static_cast<std::size_t>(l.regressors);
  l.w2 = l.b1 + h;
  l.b2 = l.w2 + kOutputs * h;
  l.count = l.b2 + kOutputs;
  return l;
}

// Offsets (in doubles, into Model::weights) and sizes of an LSTM model's parameters.
struct LstmLayout {
  int hidden = 0, inputs = 0;  // inputs: the columns of W_ih
  std::size_t w_ih = 0, w_hh = 0, b = 0, w_out = 0, b_out = 0, count = 0;
};
constexpr LstmLayout lstm_layout(int hidden, bool command_integral = false) {
  LstmLayout l;
  l.hidden = hidden;
  l.inputs = command_integral ? 2 * kInputs : kInputs;
  const auto h = static_cast<std::size_t>(hidden);
  l.w_ih = 0;
  l.w_hh = l.w_ih + 4 * h * static_cast<std::size_t>(l.inputs);
  l.b = l.w_hh + 4 * h * h;
  l.w_out = l.b + 4 * h;
  l.b_out = l.w_out + kOutputs * h;
  l.count = l.b_out + kOutputs;
  return l;
}

inline constexpr std::size_t kMaxWeights =
    lstm_layout(kMaxLstmHidden, true).count > narx_layout(kMaxNarxHidden, kMaxDelays, kMaxDelays, true).count
        ? lstm_layout(kMaxLstmHidden, true).count
        : narx_layout(kMaxNarxHidden, kMaxDelays, kMaxDelays, true).count;
// The largest network part, and the largest file (with the largest attachment).
inline constexpr std::size_t kMaxNetworkBytes =
    kHeaderBytes + kNormBytes + kIntegralNormBytes + kMaxWeights * 8 + 4;
inline constexpr std::size_t kMaxBytes = kMaxNetworkBytes + 12 + kMaxAttachmentBytes;

// Per-channel affine normalisation: x_n = (x - offset) / scale.
template <int N>
struct Normalisation {
  std::array<double, N> offset{};
  std::array<double, N> scale{};
  constexpr Normalisation() { scale.fill(1.0); }
};

// A model in memory. Fixed capacity (about 590 KB, the weights of an LSTM-128 with the command integral):
// keep one in static or caller-owned storage, never on a real-time thread's stack.
struct Model {
  Kind kind = Kind::narx;
  std::uint16_t hidden = 0;
  std::uint16_t output_delays = 0;  // NARX ny (0 for LSTM)
  std::uint16_t input_delays = 0;   // NARX nu (0 for LSTM)
  bool command_integral = false;    // the command-integral inputs (kFlagCommandIntegral)
  std::uint32_t dt_us = 10000;      // the step the model was trained at
  Normalisation<kInputs> input_norm;
  Normalisation<kOutputs> output_norm;
  Normalisation<kInputs> integral_norm;       // with command_integral
  std::array<double, kMaxWeights> weights{};  // the first weight_count() are used, layout above

  // Weights the dimensions call for (0 if the kind is unknown). Real-time safe: no allocation.
  std::size_t weight_count() const;
  // The parameter layout for this model's dimensions (meaningful for its kind). Real-time safe: no
  // allocation.
  NarxLayout narx() const { return narx_layout(hidden, output_delays, input_delays, command_integral); }
  LstmLayout lstm() const { return lstm_layout(hidden, command_integral); }
};

// Why a model was refused: the field at fault and a short human-readable reason.
struct ModelError {
  std::string_view field;   // e.g. "kind", "hidden", "weights", "crc"
  std::string_view reason;  // e.g. "exceeds 128 for an LSTM"
  int index = -1;           // the channel or weight index (or -1) the field refers to
};

// Checks an in-memory model: kind, dimensions within the maxima, dt, finite normalisation with positive
// scales, finite weights. Real-time safe: no allocation (reads weight_count() doubles).
bool check(const Model& model, ModelError& error);

// Bytes that serialize(model, out, attachment) writes (0 if the dimensions are invalid or the attachment is
// larger than kMaxAttachmentBytes). Real-time safe: no allocation.
std::size_t serialized_size(const Model& model, std::span<const std::uint8_t> attachment = {});

// Writes the model (and the attachment, if not empty) into out (at least serialized_size bytes) with its
// CRCs; returns the bytes written, or 0 if the model does not pass check(), the attachment is too large or
// out is too small. Version 1 when neither the command integral nor an attachment is used, else version 2.
// Real-time safe: no allocation.
std::size_t serialize(const Model& model, std::span<std::uint8_t> out,
                      std::span<const std::uint8_t> attachment = {});

// Parses and checks the format (size, magic, version, kind, flags, dimensions, weight count, CRC, dt, finite
// normalisation with positive scales, finite weights, the attachment's frame and CRC). On success writes
// `out` (and, if `attachment` is not null, points it at the attachment's bytes inside `bytes`, empty if
// none); on failure fills `error` and leaves `out` untouched. Real-time safe: a first pass checks every field
// in the bytes, a second decodes.
bool parse(std::span<const std::uint8_t> bytes, Model& out, ModelError& error,
           std::span<const std::uint8_t>* attachment = nullptr);

// FNV-1a 64 over the network part as serialize() writes it without an attachment (CRC included): the
// fingerprint a plan records. Never 0 (0 means "no model" in a plan; a hash of 0 is reported as 1). Returns 0
// for a model that does not pass check(). Real-time safe: no allocation (the model is hashed as it would be
// serialized).
std::uint64_t fingerprint(const Model& model);
// FNV-1a 64 of arbitrary bytes (never 0): equals fingerprint(model) for the bytes of a model file without an
// attachment. Real-time safe: no allocation.
std::uint64_t fingerprint(std::span<const std::uint8_t> serialized);

// Views of the weights with the documented shapes (Eigen maps over Model::weights, no copy). The caller
// guarantees the model's kind. Real-time safe: no allocation.
using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
struct NarxWeights {
  Eigen::Map<const RowMajorMatrix> w1, w2;
  Eigen::Map<const Eigen::VectorXd> b1, b2;
};
struct NarxWeightsMut {
  Eigen::Map<RowMajorMatrix> w1, w2;
  Eigen::Map<Eigen::VectorXd> b1, b2;
};
struct LstmWeights {
  Eigen::Map<const RowMajorMatrix> w_ih, w_hh, w_out;
  Eigen::Map<const Eigen::VectorXd> b, b_out;
};
struct LstmWeightsMut {
  Eigen::Map<RowMajorMatrix> w_ih, w_hh, w_out;
  Eigen::Map<Eigen::VectorXd> b, b_out;
};
inline NarxWeights narx_weights(const Model& m) {
  const NarxLayout l = m.narx();
  const double* w = m.weights.data();
  return {{w + l.w1, l.hidden, l.regressors},
          {w + l.w2, kOutputs, l.hidden},
          {w + l.b1, l.hidden},
          {w + l.b2, kOutputs}};
}
inline NarxWeightsMut narx_weights(Model& m) {
  const NarxLayout l = m.narx();
  double* w = m.weights.data();
  return {{w + l.w1, l.hidden, l.regressors},
          {w + l.w2, kOutputs, l.hidden},
          {w + l.b1, l.hidden},
          {w + l.b2, kOutputs}};
}
inline LstmWeights lstm_weights(const Model& m) {
  const LstmLayout l = m.lstm();
  const double* w = m.weights.data();
  return {{w + l.w_ih, 4 * l.hidden, l.inputs},
          {w + l.w_hh, 4 * l.hidden, l.hidden},
          {w + l.w_out, kOutputs, l.hidden},
          {w + l.b, 4 * l.hidden},
          {w + l.b_out, kOutputs}};
}
inline LstmWeightsMut lstm_weights(Model& m) {
  const LstmLayout l = m.lstm();
  double* w = m.weights.data();
  return {{w + l.w_ih, 4 * l.hidden, l.inputs},
          {w + l.w_hh, 4 * l.hidden, l.hidden},
          {w + l.w_out, kOutputs, l.hidden},
          {w + l.b, 4 * l.hidden},
          {w + l.b_out, kOutputs}};
}

}  // namespace lancio::model
