// One smacsim episode as an animated SVG a person can watch in a browser: the map's
// pathable cells, units (allies blue, enemies red) with health bars, attack and heal
// lines, deaths, and the result.
#pragma once

#include <string>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"

namespace utopia::runner {

struct RenderOptions {
  std::string map = "3m";
  uint64_t seed = 0;
  double seconds_per_step = 0.25;  // playback speed (SMAC's step is 0.5 game seconds)
  int still_frame = -1;            // >= 0: a still picture of the state after that many steps
};

struct RenderResult {
  int steps = 0;
  bool won = false;
  double episode_return = 0;
};

// Plays one greedy episode of `algorithm` on a smacsim env made by `make_env` and
// writes the SVG to `path`.
RenderResult render_episode(algos::Algorithm& algorithm, const envs::EnvMaker& make_env,
                            const RenderOptions& options, const std::string& path);

}  // namespace utopia::runner
