// The data-parallel layer on c10d: each test runs W ranks as threads of this process,
// each with its own TCPStore client and ProcessGroupGloo over 127.0.0.1.
#include <atomic>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/algos/algorithm.h"
#include "utopia/algos/ppo/masks.h"
#include "utopia/algos/ppo/return_scale.h"
#include "utopia/distributed/gradient_average.h"
#include "utopia/distributed/group.h"
#include "utopia/distributed/local_launch.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/experiment.h"

using namespace utopia;
using distributed::Group;

namespace {

// Runs fn(group) on `world` ranks at once; rethrows the first rank's exception.
void on_ranks(int world, const std::function<void(Group&)>& fn, double timeout_seconds = 60) {
  const int port = distributed::free_local_port();
  std::vector<std::thread> threads;
  std::exception_ptr first;
  std::mutex m;
  for (int r = 0; r < world; ++r)
    threads.emplace_back([&, r] {
      try {
        distributed::WorldInfo w;
        w.rank = r;
        w.size = world;
        w.local_rank = r;
        w.master_port = port;
        distributed::GroupOptions o;
        o.timeout = std::chrono::milliseconds(static_cast<int64_t>(timeout_seconds * 1000));
        Group group(w, o);
        fn(group);
      } catch (...) {
        std::lock_guard<std::mutex> lock(m);
        if (!first) first = std::current_exception();
      }
    });
  for (auto& t : threads) t.join();
  if (first) std::rethrow_exception(first);
}

data::EpisodeBatch episodes_of(const data::EpisodeBatch& b, int from, int count) {
  data::EpisodeBatch out;
  out.resize(b.shape, count);
  const auto copy = [&](const auto& src, auto& dst) {
    const size_t per = src.size() / static_cast<size_t>(b.n_episodes);
    std::copy_n(src.begin() + static_cast<std::ptrdiff_t>(per * static_cast<size_t>(from)),
                per * static_cast<size_t>(count), dst.begin());
  };
  copy(b.obs, out.obs);
  copy(b.state, out.state);
  copy(b.avail, out.avail);
  copy(b.actions, out.actions);
  copy(b.reward, out.reward);
  copy(b.terminated, out.terminated);
  copy(b.filled, out.filled);
  copy(b.length, out.length);
  return out;
}

// `episodes` mmdp episodes of uniform random play (k = 2 distractors), seed 5.
data::EpisodeBatch random_episodes(const runner::Experiment& x, int episodes) {
  auto random = runner::parse_experiment({{"env", x.config["env"]}, {"algo", {{"name", "random"}}}},
                                         "random");
  auto policy = random.make_algorithm(x.make_env()->spec(), 5);
  runner::EpisodeRunner runner(x.make_env, episodes, 5);
  data::EpisodeBatch batch;
  runner.run(*policy, 0, true, &batch);
  return batch;
}

struct ParameterDifference {
  double largest = 0;
  double share_above_1e6 = 0;  // of the parameters, the share that differ by more than 1e-6
};

// Trains one algorithm on all `episodes` and a 2-rank group on halves of them (rank r
// gets the r-th half); how the parameters differ after `train_calls` train() calls.
ParameterDifference two_ranks_against_one(const runner::Experiment& x,
                                          const data::EpisodeBatch& episodes, int train_calls) {
  const auto spec = x.make_env()->spec();
  auto make = [&] {
    torch::manual_seed(3);  // the same initial parameters for every copy
    return x.make_algorithm(spec, 7);
  };
  auto one = make();
  std::vector<std::unique_ptr<algos::Algorithm>> ranks;
  ranks.push_back(make());
  ranks.push_back(make());
  const int half = episodes.n_episodes / 2;
  one->begin_episodes(episodes.n_episodes);
  one->observe(episodes);
  for (int k = 0; k < train_calls; ++k) one->train(1000 * (k + 1), episodes.n_episodes);
  on_ranks(2, [&](Group& group) {
    auto& algorithm = *ranks[static_cast<size_t>(group.rank())];
    algorithm.join(group);
    algorithm.begin_episodes(half);
    algorithm.observe(episodes_of(episodes, group.rank() * half, half));
    for (int k = 0; k < train_calls; ++k) algorithm.train(1000 * (k + 1), episodes.n_episodes);
  });
  const auto a = one->parameter_snapshot(), b0 = ranks[0]->parameter_snapshot(),
             b1 = ranks[1]->parameter_snapshot();
  REQUIRE(a.size() == b0.size());
  REQUIRE(b0 == b1);  // the ranks agree to the bit
  ParameterDifference d;
  int64_t above = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double diff = std::abs(double(a[i]) - b0[i]);
    d.largest = std::max(d.largest, diff);
    above += diff > 1e-6;
  }
  d.share_above_1e6 = static_cast<double>(above) / static_cast<double>(a.size());
  return d;
}

}  // namespace

TEST_CASE("a group sums, gathers, broadcasts and agrees on min and max", "[distributed]") {
  on_ranks(3, [](Group& g) {
    std::vector<torch::Tensor> t = {torch::tensor({1.0f, 2.0f}) * (g.rank() + 1),
                                    torch::tensor({int64_t{10}})};
    g.allreduce_sum(t);
    CHECK(t[0][0].item<float>() == 6.0f);  // 1 + 2 + 3
    CHECK(t[0][1].item<float>() == 12.0f);
    CHECK(t[1].item<int64_t>() == 30);
    CHECK(g.sum(0.5) == 1.5);
    CHECK(g.min(int64_t{4} - g.rank()) == 2);
    CHECK(g.max(int64_t{4} - g.rank()) == 4);
    const auto all = g.allgather("rank" + std::to_string(g.rank()));
    CHECK(all == std::vector<std::string>{"rank0", "rank1", "rank2"});
    CHECK(g.members().size() == 3);
    std::vector<torch::Tensor> b = {torch::full({2}, double(g.rank() + 7), torch::kFloat64)};
    g.broadcast(b, 0);
    CHECK(b[0][1].item<double>() == 7.0);
    g.barrier();
  });
}

TEST_CASE("the ring sum is exact and the same on every rank, in chunks of any size",
          "[distributed]") {
  on_ranks(3, [](Group& g) {
    // 1003 elements: chunks of 334, 334 and 335; element i sums to (1 + 2 + 3) i.
    auto index = torch::arange(1003, torch::kFloat32);
    std::vector<torch::Tensor> t = {index * (g.rank() + 1),
                                    torch::arange(20, torch::kInt64) * (g.rank() + 1)};
    g.allreduce_sum(t);
    CHECK(torch::equal(t[0], index * 6));
    CHECK(torch::equal(t[1], torch::arange(20, torch::kInt64) * 6));
    CHECK(g.all_stats().calls == 2);
    CHECK(g.all_stats().bytes == 1003 * 4 + 20 * 8);
  });
}

TEST_CASE("gradients are averaged with each rank's sample count as its weight", "[distributed]") {
  on_ranks(2, [](Group& g) {
    auto w = torch::zeros({2}, torch::requires_grad());
    auto unused = torch::zeros({1}, torch::requires_grad());  // no gradient on either rank
    // rank 0: gradient (1, 2) over 1 sample; rank 1: (5, 6) over 3 samples.
    auto target = g.rank() == 0 ? torch::tensor({1.0f, 2.0f}) : torch::tensor({5.0f, 6.0f});
    (w * target).sum().backward();
    distributed::average_gradients(&g, {w, unused}, g.rank() == 0 ? 1.0 : 3.0);
    // (1 * (1, 2) + 3 * (5, 6)) / 4 = (4, 5)
    CHECK(w.grad()[0].item<float>() == 4.0f);
    CHECK(w.grad()[1].item<float>() == 5.0f);
    CHECK(unused.grad()[0].item<float>() == 0.0f);
  });
}

TEST_CASE("gradients larger than a bucket arrive whole", "[distributed]") {
  on_ranks(2, [](Group& g) {
    const int64_t n = distributed::kBucketFloats + 5;
    std::vector<torch::Tensor> params = {torch::zeros({n}, torch::requires_grad()),
                                         torch::zeros({7}, torch::requires_grad())};
    (params[0].sum() * (g.rank() + 1) + params[1].sum() * 10 * (g.rank() + 1)).backward();
    distributed::average_gradients(&g, params);
    CHECK(params[0].grad().min().item<float>() == 1.5f);  // (1 + 2) / 2
    CHECK(params[0].grad().max().item<float>() == 1.5f);
    CHECK(params[1].grad()[6].item<float>() == 15.0f);
  });
}

TEST_CASE("advantages normalised over ranks equal those of one process", "[distributed]") {
  torch::manual_seed(1);
  auto x = torch::randn({6, 5});
  auto mask = (torch::rand({6, 5}) > 0.3).to(torch::kFloat32);
  auto whole = algos::masked_normalize(x, mask);
  on_ranks(2, [&](Group& g) {
    auto mine = algos::masked_normalize(x.slice(0, 3 * g.rank(), 3 * g.rank() + 3),
                                        mask.slice(0, 3 * g.rank(), 3 * g.rank() + 3), &g);
    CHECK(torch::allclose(mine, whole.slice(0, 3 * g.rank(), 3 * g.rank() + 3), 1e-5, 1e-6));
  });
}

TEST_CASE("the return spread over ranks is the mean of the ranks' spreads", "[distributed]") {
  // Rank 0 holds 0..100 (spread 90), rank 1 the same times 3 (spread 270): both get 180.
  on_ranks(2, [&](Group& g) {
    auto returns = torch::arange(101, torch::kFloat32) * (1 + 2 * g.rank());
    CHECK(algos::masked_percentile_range(returns, torch::ones({101}), 0.05, 0.95, &g) ==
          Approx(180.0));
  });
}

// The tolerance: one process sums a batch's losses in one order, two ranks in two halves
// and then across ranks; float32 rounding differs by ~1e-7 relative per sum, and Adam
// turns a gradient's relative error into a step's, so after a few steps of lr 5e-4 the
// parameters differ by ~1e-7..1e-6. 1e-5 would still catch a wrong weight (a plain mean
// of unequal halves moves them by ~1e-4 and more).
TEST_CASE("QMIX on 2 ranks takes the steps one process takes on the same global batch",
          "[distributed]") {
  auto x = runner::parse_experiment(
      {{"env", {{"name", "mmdp"}, {"wrappers", {{{"name", "distractors"}, {"k", 2}}}}}},
       {"algo",
        {{"name", "qmix"}, {"batch_size", 8}, {"updates_per_batch", 3}, {"rnn_hidden", 16}}}},
      "qmix");
  const auto episodes = random_episodes(x, 8);
  CHECK(two_ranks_against_one(x, episodes, 2).largest < 1e-5);
}

TEST_CASE("MAPPO on 2 ranks takes the steps one process takes on the same global batch",
          "[distributed]") {
  auto x = runner::parse_experiment(
      {{"env", {{"name", "mmdp"}, {"wrappers", {{{"name", "distractors"}, {"k", 2}}}}}},
       {"algo", {{"name", "mappo"}, {"num_mini_batch", 1}, {"ppo_epochs", 3}, {"hidden", 16}}}},
      "mappo");
  const auto episodes = random_episodes(x, 8);
  CHECK(two_ranks_against_one(x, episodes, 2).largest < 1e-5);
}

// UTOPIA draws noise everywhere (diffusion steps, latent samples, imagined actions,
// imagination starts, mini-batches): every draw is made for the global batch and each
// rank keeps its rows (modules::BatchNoise), so the two ranks' rows get the noise the
// one process's rows get. The world model sees all 8 episodes (batch_size 8, whole
// episodes), the diffusion and guidance a random 20 of the global steps, PPO 24 starts
// drawn over both ranks' candidates in 2 mini-batches.
// After one round (a diffusion, a guidance and a world-model step, 4 PPO steps) the
// tolerance is the one above. Later rounds add Adam's amplification: it divides each
// gradient component by its own running magnitude, so a component whose exact gradient
// is near zero (the reward trunk behind its zero-initialised output layer) steps by up
// to lr with a sign set by rounding, and the two summation orders round differently.
// Measured after 3 rounds: 56 of 32956 parameters differ by more than 1e-6, the largest
// by 3.0e-5. So then: at most 0.5% of parameters beyond 1e-6 and none beyond 1e-4 (the
// smallest lr is 3e-4). A rank drawing other noise, a wrong weight or a missing sum
// moves a whole module by ~lr (the smallest, the actor, has over 256 parameters: 0.8%).
TEST_CASE("UTOPIA on 2 ranks takes the steps one process takes on the same global batch",
          "[distributed]") {
  auto x = runner::parse_experiment(
      {{"env", {{"name", "mmdp"}, {"wrappers", {{{"name", "distractors"}, {"k", 2}}}}}},
       {"algo",
        {{"name", "utopia"},
         {"prefill_steps", 0},
         {"model_updates_per_step", 0.001},
         {"behaviour_updates_per_step", 0.001},
         {"world_model",
          {{"batch_size", 8},
           {"deter", 16},
           {"hidden", 16},
           {"embed", 16},
           {"groups", 4},
           {"classes", 4}}},
         {"diffusion", {{"width", 16}, {"batch_rows", 40}}},
         {"guidance", {{"hidden", 16}}},
         {"behaviour", {{"starts", 24}, {"hidden", 16}, {"num_mini_batch", 2}, {"ppo_epochs", 2}}},
         {"horizon", {{"mode", "fixed"}, {"fixed", 4}}}}}},
      "utopia");
  const auto episodes = random_episodes(x, 8);
  CHECK(two_ranks_against_one(x, episodes, 1).largest < 1e-5);
  const ParameterDifference later = two_ranks_against_one(x, episodes, 3);
  CHECK(later.share_above_1e6 < 0.005);
  CHECK(later.largest < 1e-4);
  // The held-out split test: each rank's fold is its own slots' parity, so with 4 episodes
  // per rank every episode falls in the fold it has in one process. (Here each rank holds
  // as many rows of each fold as the other, so this does not tell the shares' weights
  // apart: weighting the split's by every row passes too, checked.)
  x.config["algo"]["guidance"]["split_test"] = "held_out";
  auto held_out = runner::parse_experiment(x.config, "utopia");
  CHECK(two_ranks_against_one(held_out, episodes, 1).largest < 1e-5);
  x.config["algo"]["guidance"].erase("split_test");
  // One start in all: one rank imagines nothing and steps PPO with weight 0 (what most
  // ranks do when W exceeds the starts); the steps stay those of one process.
  x.config["algo"]["behaviour"]["starts"] = 1;
  x.config["algo"]["behaviour"]["num_mini_batch"] = 1;
  auto one_start = runner::parse_experiment(x.config, "utopia");
  CHECK(two_ranks_against_one(one_start, episodes, 1).largest < 1e-5);
}

// The update on real episodes in data parallel: each rank acts in its own envs and
// trains on the episodes it collected, the gradients averaged. Without the average each
// rank's actor would follow its own episodes and the ranks would differ.
// With a KL target the ranks stop the update at the same step: the KL they test is over
// both ranks' samples.
TEST_CASE("UTOPIA's update on real episodes on 2 ranks: own episodes, one step for both",
          "[distributed][real_episodes]") {
  const bool target = GENERATE(false, true);
  nlohmann::json config = {
      {"env", {{"name", "mmdp"}, {"wrappers", {{{"name", "distractors"}, {"k", 2}}}}}},
      {"algo",
       {{"name", "utopia"},
        {"prefill_steps", 0},
        {"model_updates_per_step", 0.0},
        {"behaviour_updates_per_step", 0.0},
        {"world_model",
         {{"deter", 16}, {"hidden", 16}, {"embed", 16}, {"groups", 4}, {"classes", 4}}},
        {"diffusion", {{"width", 16}}},
        {"guidance", {{"hidden", 16}}},
        {"behaviour",
         {{"hidden", 16}, {"real_episodes", 2}, {"real_epochs", 2}, {"real_mini_batch", 2}}}}}};
  if (target) {
    config["algo"]["behaviour"]["real_epochs"] = 20;
    config["algo"]["behaviour"]["real_ratio"] = "proximal";
    config["algo"]["behaviour"]["real_target_kl"] = 1e-3;
  }
  auto x = runner::parse_experiment(config, "utopia_real");
  const auto spec = x.make_env()->spec();
  std::vector<std::unique_ptr<algos::Algorithm>> ranks;
  for (int r = 0; r < 2; ++r) {
    torch::manual_seed(3);
    ranks.push_back(x.make_algorithm(spec, 7 + static_cast<uint64_t>(r)));
  }
  const auto initial = ranks[0]->parameter_snapshot();
  std::vector<std::vector<double>> episodes(2), gradient_steps(2);
  std::vector<std::vector<float>> observed(2);
  on_ranks(2, [&](Group& group) {
    const int r = group.rank();
    auto& algorithm = *ranks[static_cast<size_t>(r)];
    algorithm.join(group);
    runner::EpisodeRunner runner(x.make_env, 2, 11 + 2 * r);  // each rank's own envs
    int64_t steps = 0;
    for (int batch = 0; batch < 2; ++batch) {
      data::EpisodeBatch collected;
      steps += group.sum(runner.run(algorithm, steps, true, &collected).env_steps);
      algorithm.observe(collected);
      auto& seen = observed[static_cast<size_t>(r)];
      seen.insert(seen.end(), collected.obs.begin(), collected.obs.end());
      for (const MetricRow& row : algorithm.train(steps, 0))
        if (row.count("real/episodes")) {
          episodes[static_cast<size_t>(r)].push_back(row.at("real/episodes"));
          if (target)
            gradient_steps[static_cast<size_t>(r)].push_back(row.at("real/gradient_steps"));
        }
    }
  });
  // One update per batch on each rank, on its own 2 episodes.
  REQUIRE(episodes[0] == std::vector<double>{2, 2});
  REQUIRE(episodes[1] == std::vector<double>{2, 2});
  REQUIRE(observed[0] != observed[1]);  // the ranks trained on different episodes
  if (target) {
    // The target stopped both updates short of their 40 steps, on both ranks alike.
    REQUIRE(gradient_steps[0] == gradient_steps[1]);
    for (double steps : gradient_steps[0]) {
      REQUIRE(steps >= 1);
      REQUIRE(steps < 40);
    }
  }
  const auto a = ranks[0]->parameter_snapshot(), b = ranks[1]->parameter_snapshot();
  REQUIRE(a != initial);
  REQUIRE(a == b);  // the ranks agree to the bit
}

TEST_CASE("a rank that leaves makes the other's collective fail, naming it", "[distributed]") {
  std::atomic<bool> failed{false};
  std::string message;
  on_ranks(
      2,
      [&](Group& g) {
        g.barrier();
        if (g.rank() == 1) return;  // leaves: its Gloo pairs close with it
        try {
          g.barrier();
        } catch (const distributed::DistributedError& e) {
          failed = true;
          message = e.what();
        }
      },
      10);
  REQUIRE(failed);
  CHECK_THAT(message, Catch::Contains("rank 0 of 2: a barrier failed"));
  CHECK_THAT(message, Catch::Contains("Stopped answering: rank 1 on"));
}

TEST_CASE("the world comes from torchrun's variables, or from Slurm's inside an srun step",
          "[distributed]") {
  const auto clear_launcher_variables = [] {
    for (const char* v : {"RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT",
                          "SLURM_PROCID", "SLURM_NTASKS", "SLURM_LOCALID", "SLURM_STEP_ID"})
      unsetenv(v);
  };
  clear_launcher_variables();
  CHECK_FALSE(distributed::world_from_environment());  // one process

  setenv("WORLD_SIZE", "4", 1);
  setenv("RANK", "2", 1);
  setenv("LOCAL_RANK", "0", 1);
  setenv("MASTER_ADDR", "node7", 1);
  setenv("MASTER_PORT", "29600", 1);
  auto w = distributed::world_from_environment();
  REQUIRE(w);
  CHECK(w->size == 4);
  CHECK(w->rank == 2);
  CHECK(w->local_rank == 0);
  CHECK(w->master_addr == "node7");
  CHECK(w->master_port == 29600);
  setenv("RANK", "4", 1);
  CHECK_THROWS_WITH(distributed::world_from_environment(),
                    "the environment variable RANK is \"4\"; expected an integer in [0, 3].");
  clear_launcher_variables();

  // A batch script (or an salloc shell) has SLURM_NTASKS but is no rank of a step.
  setenv("SLURM_NTASKS", "2", 1);
  setenv("SLURM_PROCID", "0", 1);
  CHECK_FALSE(distributed::world_from_environment());
  setenv("SLURM_STEP_ID", "0", 1);
  setenv("SLURM_PROCID", "1", 1);
  setenv("SLURM_LOCALID", "1", 1);
  w = distributed::world_from_environment();
  REQUIRE(w);
  CHECK(w->size == 2);
  CHECK(w->rank == 1);
  CHECK(w->local_rank == 1);
  CHECK(w->master_addr == "127.0.0.1");
  CHECK(w->master_port == 29500);
  clear_launcher_variables();
}
