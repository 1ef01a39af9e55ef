#pragma once
// The trials tests/babble/fake_stack writes (and stacks_test expects): pure functions of the session and the
// trial index, as a stack with --sim-reset gives them. Every fourth trial is discarded; in the throws regime
// the trials whose plan releases the ball get a line.
#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "lancio/host/babble.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::test {

inline dataset::Trial fake_trial(const babble::GeneratorConfig& g, std::uint32_t i) {
  dataset::Trial t;
  t.meta.index = i;
  t.meta.seed = babble::trial_seed(g.seed, i);
  t.meta.sinusoids = static_cast<std::uint8_t>(babble::sinusoids_for(i, g.trials));
  t.meta.kept = i % 4 != 3;
  if (!t.meta.kept) t.meta.reason = "left the safety zone (Y below 0.47 m)";
  t.steps.resize(3 + i % 5);
  for (std::size_t k = 0; k < t.steps.size(); ++k) {
    t.steps[k].command[0] = static_cast<double>(i) + 0.001 * static_cast<double>(k);
    t.steps[k].joints[3] = 50.0 + static_cast<double>(i);
    t.steps[k].palm = {0.1, 0.55 + 0.001 * static_cast<double>(i), 0.26};
  }
  return t;
}

inline std::optional<std::string> fake_throw_line(const babble::GeneratorConfig& g, std::uint32_t i) {
  if (!g.throws()) return std::nullopt;
  const int release = babble::make_throw_plan(g, babble::make_throw_primitive(g, i))->release_step;
  if (release < 0) return std::nullopt;
  nlohmann::json j;
  j["index"] = i;
  j["release_step"] = release;
  j["landing"] = {0.1, 0.0, 0.4 + 0.01 * static_cast<double>(i)};
  return j.dump() + "\n";
}

}  // namespace lancio::test
