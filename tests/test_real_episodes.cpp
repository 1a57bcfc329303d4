// The real episodes kept for the on-policy update beside imagination: padding, masks and
// termination on hand values, prefill's and evaluation's batches dropped, and the
// checkpoint round trip (a corrupt one refused).
#include <sstream>
#include <string>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/algos/model_based/real_episodes.h"
#include "utopia/core/errors.h"
#include "utopia/data/episode_batch.h"

using namespace utopia;

namespace {

constexpr int64_t kAgents = 2, kObs = 3, kActions = 4, kFeatures = 5, kLimit = 4;

algos::RealEpisodes make_episodes() {
  return algos::RealEpisodes({kAgents, kObs, kActions, kFeatures, kLimit});
}

// Two episodes: the first ends by the task after 2 steps, the second by the time limit.
data::EpisodeBatch two_episodes() {
  data::EpisodeBatch b;
  b.resize({static_cast<int>(kAgents), static_cast<int>(kObs), 1, static_cast<int>(kActions),
            static_cast<int>(kLimit)},
           2);
  b.length = {2, 4};
  for (int64_t t = 0; t < kLimit; ++t) {
    for (int64_t i = 0; i < 2; ++i) {
      if (t >= b.length[static_cast<size_t>(i)]) continue;
      b.reward[static_cast<size_t>(i * kLimit + t)] = static_cast<float>(10 * i + t);
      b.filled[static_cast<size_t>(i * kLimit + t)] = 1;
      for (int64_t n = 0; n < kAgents; ++n) {
        b.actions[static_cast<size_t>((i * kLimit + t) * kAgents + n)] = (t + n) % kActions;
        for (int64_t a = 0; a < kActions; ++a)  // action 3 is never available
          b.avail[static_cast<size_t>(((i * (kLimit + 1) + t) * kAgents + n) * kActions + a)] =
              a == 3 ? 0 : 1;
      }
    }
  }
  b.terminated[1] = 1;  // episode 0's last step
  return b;
}

// Records step t of both envs with values that name the env and the step.
void record_steps(algos::RealEpisodes& e) {
  for (int64_t t = 0; t < kLimit; ++t) {
    auto step = torch::tensor({0.0f, 100.0f}).view({2, 1});
    e.record(t, (step + t).view({2, 1, 1}).expand({2, kAgents, kObs}),
             (-(step + t) / 1000).expand({2, kAgents}), (step + t).expand({2, kFeatures}));
  }
}

// One batch of the two episodes, every step the actor's.
void keep_two_episodes(algos::RealEpisodes& e) {
  e.begin(2);
  record_steps(e);
  e.finish(two_episodes());
}

}  // namespace

TEST_CASE("real episodes: padded with their masks, termination and acting records",
          "[algos][real_episodes]") {
  auto e = make_episodes();
  keep_two_episodes(e);
  REQUIRE(e.pending() == 2);
  const algos::RealEpisodeBatch r = e.take();
  REQUIRE(e.pending() == 0);
  REQUIRE(r.reward.sizes() == torch::IntArrayRef({2, 4}));
  REQUIRE(r.actor_inputs.sizes() == torch::IntArrayRef({2, 4, kAgents, kObs}));
  REQUIRE(r.last.equal(torch::tensor({1, 3}, torch::kInt64)));
  REQUIRE(r.filled.equal(torch::tensor({{1.f, 1.f, 0.f, 0.f}, {1.f, 1.f, 1.f, 1.f}})));
  // The task ended episode 0; the time limit cut episode 1 (not terminal).
  REQUIRE(r.terminated.equal(torch::tensor({{0.f, 1.f, 0.f, 0.f}, {0.f, 0.f, 0.f, 0.f}})));
  REQUIRE(r.reward.equal(torch::tensor({{0.f, 1.f, 0.f, 0.f}, {10.f, 11.f, 12.f, 13.f}})));
  // What acting recorded, past each episode's end zero.
  REQUIRE(r.actor_inputs[1][2][0][0].item<float>() == 102.0f);
  REQUIRE(r.actor_inputs[0][1][1][2].item<float>() == 1.0f);
  REQUIRE(r.actor_inputs[0][2].abs().sum().item<float>() == 0.0f);
  REQUIRE(r.log_probs[1][3][1].item<float>() == Approx(-0.103f));
  REQUIRE(r.features[1][0][4].item<float>() == 100.0f);
  REQUIRE(r.actions[1][3].equal(torch::tensor({3, 0}, torch::kInt64)));
  REQUIRE(r.unavailable[0][0][0].equal(torch::tensor({false, false, false, true})));
}

TEST_CASE("real episodes: a batch with a step not the actor's is not kept",
          "[algos][real_episodes]") {
  auto e = make_episodes();
  e.begin(2);
  record_steps(e);
  e.discard();  // say, prefill's uniform actions at step 0
  e.finish(two_episodes());
  REQUIRE(e.pending() == 0);
  keep_two_episodes(e);  // the next batch is kept again
  REQUIRE(e.pending() == 2);
  e.finish(two_episodes());  // finished once only
  REQUIRE(e.pending() == 2);
}

TEST_CASE("real episodes: pending ones survive a checkpoint, a corrupt one is refused",
          "[algos][real_episodes][resume]") {
  auto e = make_episodes();
  keep_two_episodes(e);
  std::stringstream saved;
  {
    torch::serialize::OutputArchive archive;
    e.save(archive);
    archive.save_to(saved);
  }
  auto loaded = make_episodes();
  {
    torch::serialize::InputArchive archive;
    archive.load_from(saved);
    loaded.load(archive);
  }
  REQUIRE(loaded.pending() == 2);
  const auto a = e.take(), b = loaded.take();
  for (const auto& [x, y] : {std::pair{a.actor_inputs, b.actor_inputs},
                             {a.log_probs, b.log_probs},
                             {a.features, b.features},
                             {a.actions, b.actions},
                             {a.unavailable, b.unavailable},
                             {a.reward, b.reward},
                             {a.terminated, b.terminated},
                             {a.filled, b.filled}})
    REQUIRE(x.equal(y));

  // Lengths that do not add up to the stored steps (2 + 5 against 6).
  torch::serialize::OutputArchive bad;
  bad.write("real_pending/lengths", torch::tensor({2, 5}, torch::kInt64));
  bad.write("real_pending/terminated", torch::tensor({1.0f, 0.0f}));
  for (const char* key : {"inputs", "log_probs", "features", "actions", "unavailable", "reward"})
    bad.write(std::string("real_pending/") + key, torch::zeros({6}));
  std::stringstream bad_bytes;
  bad.save_to(bad_bytes);
  torch::serialize::InputArchive bad_in;
  bad_in.load_from(bad_bytes);
  auto refused = make_episodes();
  REQUIRE_THROWS_AS(refused.load(bad_in), CheckpointError);

  // A checkpoint of a build without the keys holds none pending.
  torch::serialize::OutputArchive none;
  std::stringstream none_bytes;
  none.write("other", torch::zeros({1}));
  none.save_to(none_bytes);
  torch::serialize::InputArchive none_in;
  none_in.load_from(none_bytes);
  auto empty = make_episodes();
  empty.load(none_in);
  REQUIRE(empty.pending() == 0);
}
