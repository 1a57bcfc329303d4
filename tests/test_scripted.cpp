// The scripted heuristic on hand-made smacsim 3m observations: the nearest or the
// weakest enemy in attack range, walking into range, and searching east.
#include <algorithm>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "envs/smacsim/smacsim.h"
#include "utopia/algos/scripted/scripted.h"

using namespace utopia;

namespace {

constexpr int64_t kStop = 1, kEast = 4, kFirstTarget = 6;

int feature(const envs::EnvSpec& spec, const std::string& name) {
  auto it = std::find(spec.obs_features.begin(), spec.obs_features.end(), name);
  REQUIRE(it != spec.obs_features.end());
  return static_cast<int>(it - spec.obs_features.begin());
}

// Agent 0 of 3m sees enemy 0 near and healthy and enemy 1 farther and hurt, both in
// attack range; the other agents see nothing.
struct Scene {
  envs::EnvSpec spec = envs::smacsim::Smacsim().spec();
  std::vector<float> obs;
  std::vector<uint8_t> avail;
  Scene() {
    obs.assign(static_cast<size_t>(spec.n_agents * spec.obs_dim), 0.0f);
    avail.assign(static_cast<size_t>(spec.n_agents * spec.n_actions), 0);
    for (int a = 0; a < spec.n_agents; ++a)
      for (int64_t k = kStop; k < kFirstTarget; ++k)
        avail[static_cast<size_t>(a * spec.n_actions + k)] = 1;
    auto set = [&](const std::string& name, float v) {
      obs[static_cast<size_t>(feature(spec, name))] = v;
    };
    set("enemy0_dist", 0.4f), set("enemy0_dx", 0.4f), set("enemy0_health", 1.0f);
    set("enemy1_dist", 0.6f), set("enemy1_dx", 0.6f), set("enemy1_health", 0.2f);
    avail[kFirstTarget] = avail[kFirstTarget + 1] = 1;
  }
};

std::vector<int64_t> act(algos::HeuristicOptions options, const Scene& scene) {
  algos::HeuristicPolicy policy(scene.spec, 1, options);
  policy.begin_episodes(1);
  std::vector<int64_t> actions;
  policy.act(scene.obs.data(), scene.avail.data(), 1, 0, false, actions);
  return actions;
}

}  // namespace

TEST_CASE("heuristic: nearest or weakest enemy in range, stop or search east",
          "[algos][scripted]") {
  Scene scene;
  algos::HeuristicOptions nearest;
  auto a = act(nearest, scene);
  REQUIRE(a[0] == kFirstTarget + 0);  // the nearer enemy
  REQUIRE(a[1] == kStop);             // nothing in sight: wait
  algos::HeuristicOptions weakest;
  weakest.weakest = true;
  weakest.search_east = true;
  a = act(weakest, scene);
  REQUIRE(a[0] == kFirstTarget + 1);  // the one with 0.2 health left
  REQUIRE(a[1] == kEast);             // nothing in sight: walk east to meet it
  REQUIRE(a[2] == kEast);

  // Out of attack range: walk toward the nearest enemy (east: dx > 0).
  scene.avail[kFirstTarget] = scene.avail[kFirstTarget + 1] = 0;
  REQUIRE(act(weakest, scene)[0] == kEast);
}
