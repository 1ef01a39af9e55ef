#pragma once
// Model evaluation on held-out trials (docs/design.md "Evaluation and model selection"): one-step and
// free-run (closed-loop) palm error, run through the firmware kernel (common/inference.hpp Predictor), so
// what is evaluated is exactly what lancio-rt runs.
//
// For each trial (dataset.hpp conventions): the predictor is reset at the trial start with the measured palm
// steps[0].palm and a zero command (the rest state lancio-rt uses), then
//   free run:  pred(k+1) = step(u(k))                 (own predictions fed back; LSTM: its state)
//   one step:  pred(k+1) = step(u(k), y_measured(k))  (NARX series-parallel; not defined for an LSTM)
// and the error at step k+1 is |pred(k+1) - steps[k+1].palm| (Euclidean, mm). Windows: the predictions up to
// t = 0.5, 1, 2 s after the trial start (steps 1..50, 1..100, 1..200 at 10 ms) and the whole trial; each
// window pools every (trial, step) error and reports mean, p95 (nearest rank) and max; `at_end` is the error
// at exactly the window's last step, one per trial (what a plan of that horizon is judged on).
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "lancio/common/model.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::eval {

using Vec3 = std::array<double, 3>;

struct ErrorStats {
  std::size_t samples = 0;
  double mean_mm = 0, p95_mm = 0, max_mm = 0;
};
ErrorStats stats_of(std::vector<double> errors_mm);

struct Window {
  std::string name;    // "0.5s", "1s", "2s", "trial"
  double seconds = 0;  // 0 for the whole trial
  int steps = 0;       // predictions in the window (0: whole trial)
  ErrorStats pooled;   // every step of every trial up to the window's end
  ErrorStats at_end;   // the error at the window's last step, one per trial long enough
};

// The palm velocity at each trial's fastest tick, free run against measured (central differences over two
// steps): what a throw needs from a model is its velocity where the ball leaves, and a throw releases at or
// near the palm's peak speed. Only trials whose peak speed is at least kFastTrialMS count (slow reach
// babbling is not a throw).
struct PeakVelocity {
  static constexpr double kFastTrialMS = 0.5;
  std::size_t trials = 0;
  double rms_m_s = 0, median_m_s = 0, p90_m_s = 0, max_m_s = 0;  // |v_model - v_measured|
  double speed_median_m_s = 0;                                   // the measured peak speeds
};

struct EvalResult {
  std::string kind;  // "narx" | "lstm"
  std::size_t trials = 0, predictions = 0;
  std::optional<ErrorStats> one_step;  // NARX only
  std::vector<Window> free_run;        // 0.5 s, 1 s, 2 s, whole trial
  PeakVelocity peak_velocity;          // trials = 0 when no trial is fast
};

// Predictions of the firmware kernel for one trial: pred[k] predicts steps[k+1].palm (size steps-1).
std::vector<Vec3> free_run(const model::Model& m, const dataset::Trial& t);
std::vector<Vec3> one_step(const model::Model& m, const dataset::Trial& t);

// Throws std::invalid_argument if the model does not bind to the kernel.
EvalResult evaluate(const model::Model& m, const std::vector<dataset::Trial>& trials,
                    std::uint32_t dt_us = 10000);

// SVG: predicted (free run) vs actual palm x / y / z over time for one trial.
void write_svg(const std::filesystem::path& path, const dataset::Trial& t, const std::vector<Vec3>& predicted,
               std::uint32_t dt_us, const std::string& title);

// Reads and checks a model file (throws std::runtime_error with the failing field).
std::unique_ptr<model::Model> load_model(const std::filesystem::path& path);

std::string to_json(const EvalResult& r);  // pretty-printed JSON
std::string to_text(const EvalResult& r);

// `lancio eval --model M --data D [--json] [--plot-trials 1,2 --plot-dir DIR]`. plot_trials are trial indices
// (TrialMeta::index). Evaluates the kept trials of D. Returns the exit status.
host::ExitCode cli_eval(const std::filesystem::path& model_path, const std::filesystem::path& data, bool json,
                        const std::vector<std::uint32_t>& plot_trials, const std::filesystem::path& plot_dir,
                        std::ostream& out, std::ostream& err);

}  // namespace lancio::eval
