// The episode replay buffer's checkpoint: packed rows, scattered back bit for bit.
#include <sstream>
#include <vector>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/core/errors.h"
#include "utopia/data/episode_buffer.h"

using namespace utopia;

namespace {

// Episodes of the given lengths with distinct values in every used entry and zero padding,
// as the episode runner records them.
data::EpisodeBatch make_batch(const data::EpisodeShape& s, const std::vector<int>& lengths,
                              float base) {
  data::EpisodeBatch b;
  b.resize(s, static_cast<int>(lengths.size()));
  const size_t t = static_cast<size_t>(s.max_steps), n = static_cast<size_t>(s.n_agents);
  for (size_t e = 0; e < lengths.size(); ++e) {
    const size_t len = static_cast<size_t>(lengths[e]);
    b.length[e] = static_cast<int64_t>(len);
    for (size_t k = 0; k <= len; ++k) {
      for (size_t a = 0; a < n; ++a) {
        for (size_t o = 0; o < static_cast<size_t>(s.obs_dim); ++o)
          b.obs[((e * (t + 1) + k) * n + a) * s.obs_dim + o] = base + e * 100 + k + 0.01f * o;
        for (size_t u = 0; u < static_cast<size_t>(s.n_actions); ++u)
          b.avail[((e * (t + 1) + k) * n + a) * s.n_actions + u] = (k + u) % 2;
      }
      for (size_t o = 0; o < static_cast<size_t>(s.state_dim); ++o)
        b.state[(e * (t + 1) + k) * s.state_dim + o] = base - e - k - 0.5f * o;
    }
    for (size_t k = 0; k < len; ++k) {
      for (size_t a = 0; a < n; ++a) b.actions[(e * t + k) * n + a] = static_cast<int64_t>(k % 3);
      b.reward[e * t + k] = base + 0.25f * k;
      b.terminated[e * t + k] = k + 1 == len ? 1.0f : 0.0f;
      b.filled[e * t + k] = 1.0f;
    }
  }
  return b;
}

bool same(const data::EpisodeTensors& a, const data::EpisodeTensors& b) {
  return a.obs.equal(b.obs) && a.state.equal(b.state) && a.avail.equal(b.avail) &&
         a.actions.equal(b.actions) && a.reward.equal(b.reward) &&
         a.terminated.equal(b.terminated) && a.filled.equal(b.filled);
}

}  // namespace

TEST_CASE("the replay buffer's checkpoint holds only used steps and restores every slot",
          "[data][checkpoint]") {
  const data::EpisodeShape shape{2, 3, 4, 5, 200};  // agents, obs, state, actions, limit
  data::EpisodeBuffer buffer(shape, 5);
  buffer.insert(make_batch(shape, {200, 3, 7}, 1.0f));
  buffer.insert(make_batch(shape, {1, 12, 5}, 500.0f));  // wraps: slot 0 now holds a short one
  REQUIRE(buffer.size() == 5);
  const std::vector<int64_t> slots = {0, 1, 2, 3, 4};
  auto before = buffer.gather(slots);

  torch::serialize::OutputArchive out;
  buffer.save(out);
  std::ostringstream bytes;
  out.save_to(bytes);
  // 28 used steps (+5 final observations) in 5 slots of 200: a fraction of the slots.
  std::ostringstream padded;
  {
    torch::serialize::OutputArchive whole;
    whole.write("obs", torch::zeros({5, 201, 2, 3}));
    whole.save_to(padded);
  }
  REQUIRE(bytes.str().size() < padded.str().size() / 4);

  data::EpisodeBuffer restored(shape, 5);
  torch::serialize::InputArchive in;
  const std::string payload = bytes.str();
  in.load_from(payload.data(), payload.size());
  restored.load(in);
  REQUIRE(restored.size() == 5);
  REQUIRE(same(before, restored.gather(slots)));
  REQUIRE(same(buffer.gather({1, 3}), restored.gather({1, 3})));

  // A buffer of another shape refuses it, naming the field.
  data::EpisodeBuffer other(data::EpisodeShape{2, 4, 4, 5, 200}, 5);
  torch::serialize::InputArchive again;
  again.load_from(payload.data(), payload.size());
  REQUIRE_THROWS_WITH(other.load(again),
                      Catch::Contains("\"obs\"") && Catch::Contains("does not fit"));
}

TEST_CASE("an empty replay buffer's checkpoint round-trips", "[data][checkpoint]") {
  const data::EpisodeShape shape{2, 3, 4, 5, 20};
  data::EpisodeBuffer empty(shape, 5);
  torch::serialize::OutputArchive out;
  empty.save(out);
  std::ostringstream bytes;
  out.save_to(bytes);
  const std::string payload = bytes.str();
  torch::serialize::InputArchive in;
  in.load_from(payload.data(), payload.size());
  // Loaded into a buffer that holds episodes, the empty checkpoint replaces them all.
  data::EpisodeBuffer restored(shape, 5);
  restored.insert(make_batch(shape, {4, 7, 2}, 3.0f));
  REQUIRE(restored.size() == 3);
  restored.load(in);
  REQUIRE(restored.size() == 0);
  // ... and the ring restarts at slot 0: the next episode lands there, alone.
  const auto slots = restored.insert(make_batch(shape, {4}, 1.0f));
  REQUIRE(slots == std::vector<int64_t>{0});
  REQUIRE(restored.size() == 1);
  auto one = restored.gather({0});
  REQUIRE(one.actions.size(1) == 4);
  REQUIRE(one.reward.sum().item<float>() == Approx(4 * 1.0f + 0.25f * (0 + 1 + 2 + 3)));
}
