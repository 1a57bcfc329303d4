// Checkpoints: round trip, exact resume, refusal of damaged or foreign checkpoints.
#include <csignal>
#include <filesystem>
#include <fstream>

#include <sys/resource.h>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "resume_check.h"
#include "run_test_util.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/core/metrics.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/trainer.h"

using namespace utopia;
namespace fs = std::filesystem;
using test::final_parameters;
using test::same_rows;
using test::timeless_rows;

namespace {

runner::TrainerOptions quiet() {
  runner::TrainerOptions o;
  o.quiet = true;
  return o;
}

// Env steps of the checkpoints the last session of a run wrote, from its log.txt
// ("checkpoint .../ckpt-N.utck" lines after the last "resuming" line).
std::vector<int64_t> checkpoint_steps_logged(const std::string& run_dir) {
  std::ifstream in(fs::path(run_dir) / "log.txt");
  std::vector<int64_t> steps;
  for (std::string line; std::getline(in, line);) {
    if (line.find("  resuming ") != std::string::npos) steps.clear();
    auto at = line.find("/ckpt-");
    if (line.find("  checkpoint ") != std::string::npos && at != std::string::npos)
      steps.push_back(std::stoll(line.substr(at + 6, 12)));
  }
  return steps;
}

}  // namespace

TEST_CASE("QMIX: a run stopped at N and resumed to 2N equals the uninterrupted run",
          "[runner][resume]") {
  for (int num_envs : {1, 3}) {
    INFO("num_envs " << num_envs);
    auto x = runner::parse_experiment(test::small_qmix_config(1600, num_envs), "resume");
    std::string full = test::fresh_dir("resume_full");
    std::string parts = test::fresh_dir("resume_parts");

    auto a = runner::train(x, full, quiet());
    REQUIRE(a.finished);

    auto stop_at_half = quiet();
    stop_at_half.stop_when = [](int64_t steps) { return steps >= 800; };
    auto b1 = runner::train(x, parts, stop_at_half);
    REQUIRE_FALSE(b1.finished);
    REQUIRE(b1.summary["env_steps"].get<int64_t>() >= 800);
    REQUIRE(b1.summary["env_steps"].get<int64_t>() < 1600);
    auto resume = quiet();
    resume.resume = true;
    auto b2 = runner::train(x, parts, resume);
    REQUIRE(b2.finished);

    auto rows_a = timeless_rows(full), rows_b = timeless_rows(parts);
    REQUIRE(rows_a.size() >= 10);
    REQUIRE(same_rows(rows_a, rows_b));
    REQUIRE(a.summary["episodes"] == b2.summary["episodes"]);
    REQUIRE(a.summary["eval_return_mean"] == b2.summary["eval_return_mean"]);
    auto pa = final_parameters(x, full), pb = final_parameters(x, parts);
    REQUIRE(pa.size() > 1000);
    REQUIRE(pa == pb);  // bit for bit

    // A run that died after a scheduled checkpoint (its stop checkpoint removed) resumes
    // from that one, ends the same, and checkpoints where the uninterrupted run did (not
    // again after its first batch).
    std::string crashed = test::fresh_dir("resume_crashed");
    REQUIRE_FALSE(runner::train(x, crashed, stop_at_half).finished);
    fs::remove(list_checkpoints((fs::path(crashed) / "checkpoints").string()).back().path);
    const int64_t restart =
        list_checkpoints((fs::path(crashed) / "checkpoints").string()).back().env_steps;
    REQUIRE(runner::train(x, crashed, resume).finished);
    REQUIRE(same_rows(rows_a, timeless_rows(crashed)));
    auto after_restart = [&](const std::string& dir) {
      std::vector<int64_t> steps;
      for (int64_t step : checkpoint_steps_logged(dir))
        if (step > restart) steps.push_back(step);
      return steps;
    };
    auto expected = after_restart(full);
    REQUIRE(expected.size() >= 2);
    REQUIRE(after_restart(crashed) == expected);

    // Resumed under another checkpoint schedule (every 100 steps, 40 kept; the run saved
    // every 700): the same numbers, and from the stop on a checkpoint in each hundred.
    auto every_100 = test::small_qmix_config(1600, num_envs);
    every_100["checkpoint"] = {{"interval", 100}, {"keep", 40}};
    const auto x100 = runner::parse_experiment(every_100, "resume");
    std::string rescheduled = test::fresh_dir("resume_rescheduled");
    REQUIRE_FALSE(runner::train(x, rescheduled, stop_at_half).finished);
    const int64_t stopped =
        list_checkpoints((fs::path(rescheduled) / "checkpoints").string()).back().env_steps;
    REQUIRE(runner::train(x100, rescheduled, resume).finished);
    REQUIRE(same_rows(rows_a, timeless_rows(rescheduled)));
    REQUIRE(final_parameters(x100, rescheduled) == pa);
    std::vector<int64_t> hundreds;
    for (const auto& c : list_checkpoints((fs::path(rescheduled) / "checkpoints").string()))
      if (c.env_steps > stopped) hundreds.push_back(c.env_steps / 100);
    REQUIRE(hundreds.size() >= 6);  // of the 8 hundreds from 800 to 1600
    for (size_t i = 1; i < hundreds.size(); ++i) REQUIRE(hundreds[i] > hundreds[i - 1]);
  }
}

TEST_CASE("a checkpoint round-trips the whole algorithm, generators included",
          "[runner][checkpoint]") {
  auto x = runner::parse_experiment(test::small_qmix_config(400, 2), "roundtrip");
  std::string dir = test::fresh_dir("roundtrip");
  runner::train(x, dir, quiet());
  auto spec = x.make_env()->spec();
  auto path = list_checkpoints((fs::path(dir) / "checkpoints").string()).back().path;
  auto one = x.make_algorithm(spec, 1), two = x.make_algorithm(spec, 2);
  runner::load_algorithm(path, x.config, *one);
  runner::load_algorithm(path, x.config, *two);
  REQUIRE(one->parameter_snapshot() == two->parameter_snapshot());
  // Same exploration draws and the same training step after loading.
  auto env = x.make_env();
  env->reset(5);
  std::vector<float> obs(static_cast<size_t>(spec.n_agents * spec.obs_dim));
  std::vector<uint8_t> avail(static_cast<size_t>(spec.n_agents * spec.n_actions));
  env->write_obs(obs.data());
  env->write_avail_actions(avail.data());
  std::vector<int64_t> a1, a2;
  one->begin_episodes(1);
  two->begin_episodes(1);
  for (int i = 0; i < 50; ++i) {
    one->act(obs.data(), avail.data(), 1, 0, true, a1);
    two->act(obs.data(), avail.data(), 1, 0, true, a2);
    REQUIRE(a1 == a2);
  }
  auto r1 = one->train(400, 1000), r2 = two->train(400, 1000);
  REQUIRE(r1.size() == 1);
  REQUIRE(r1[0] == r2[0]);
  REQUIRE(one->parameter_snapshot() == two->parameter_snapshot());
}

TEST_CASE("a damaged, missing or foreign checkpoint is refused and nothing restarts",
          "[runner][checkpoint]") {
  auto x = runner::parse_experiment(test::small_qmix_config(400, 1), "damaged");
  std::string dir = test::fresh_dir("damaged");
  auto stop = quiet();
  stop.stop_when = [](int64_t steps) { return steps >= 200; };
  runner::train(x, dir, stop);
  auto checkpoints = list_checkpoints((fs::path(dir) / "checkpoints").string());
  REQUIRE(checkpoints.size() == 1);
  const std::string path = checkpoints.back().path;
  auto rows_before = read_metrics_jsonl((fs::path(dir) / "metrics.jsonl").string()).size();

  // A different config (another learning rate) is refused.
  auto other = test::small_qmix_config(400, 1);
  other["algo"]["lr"] = 0.01;
  auto resume = quiet();
  resume.resume = true;
  REQUIRE_THROWS_WITH(runner::train(runner::parse_experiment(other, "damaged"), dir, resume),
                      Catch::Contains("different experiment config"));
  // A raised budget is fine (checked below after damage is repaired).

  std::string backup = path + ".bak";
  fs::copy_file(path, backup);
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(fs::file_size(path) / 2));
    f.put('\x5a');
    f.put('\xa5');
  }
  REQUIRE_THROWS_AS(runner::train(x, dir, resume), CheckpointError);
  REQUIRE_THROWS_WITH(runner::train(x, dir, resume), Catch::Contains(path));
  fs::resize_file(path, fs::file_size(path) / 3);
  REQUIRE_THROWS_WITH(runner::train(x, dir, resume), Catch::Contains("truncated"));
  REQUIRE(read_metrics_jsonl((fs::path(dir) / "metrics.jsonl").string()).size() == rows_before);

  fs::rename(backup, path);
  auto done = runner::train(x, dir, resume);
  REQUIRE(done.finished);

  // A run stopped before its first checkpoint resumes from its beginning, in place: the
  // same metrics rows as a run started anew (apart from timing columns).
  std::string empty = test::fresh_dir("no_checkpoint");
  runner::write_json_file((fs::path(empty) / "metrics.jsonl").string(), nlohmann::json::object());
  auto again = runner::train(x, empty, resume);
  REQUIRE(again.finished);
  std::string anew = test::fresh_dir("no_checkpoint_anew");
  runner::TrainerOptions quiet = resume;
  quiet.resume = false;
  REQUIRE(runner::train(x, anew, quiet).finished);
  auto rows = [](const std::string& d) {
    auto out = read_metrics_jsonl((fs::path(d) / "metrics.jsonl").string());
    for (auto& row : out) {
      row.erase("wall_seconds");
      row.erase("charts/SPS");
    }
    return out;
  };
  REQUIRE(rows(empty).size() >= 2);
  REQUIRE(test::same_rows(rows(empty), rows(anew)));
  REQUIRE_THAT(test::read_text((fs::path(empty) / "log.txt").string()),
               Catch::Contains("has no checkpoint yet: starting it from the beginning"));
}

TEST_CASE("a checkpoint of an earlier build, which lacks keys added since, still matches",
          "[runner][checkpoint]") {
  const nlohmann::json older = {{"algo", {{"name", "utopia"}, {"world_model", {{"deter", 64}}}}},
                                {"train", {{"seed", 1}}}};
  const nlohmann::json ours = {
      {"algo", {{"name", "utopia"}, {"world_model", {{"deter", 64}, {"sequence_length", 0}}}}},
      {"train", {{"seed", 1}, {"threads", 1}}},
      {"eval", {{"episodes", 4}}}};
  REQUIRE(runner::without_keys_absent_from(ours, older) == older);
  // A key both have still counts, at any depth; one the older config has and ours lacks
  // (a key removed since) is a difference too.
  auto changed = ours;
  changed["algo"]["world_model"]["deter"] = 32;
  REQUIRE(runner::without_keys_absent_from(changed, older) != older);
  auto removed = ours;
  removed["train"].erase("seed");
  REQUIRE(runner::without_keys_absent_from(removed, older) != older);
}

TEST_CASE("a checkpoint write that runs out of space fails cleanly and keeps the last one",
          "[runner][checkpoint]") {
  // A file-size limit stands in for a full disk: writes past 1 MiB fail (EFBIG).
  fs::path dir = test::fresh_dir("ckpt_full");
  const std::string old_path = checkpoint_path(dir.string(), 100);
  write_checkpoint_file(old_path, std::string(1000, 'x'));
  torch::serialize::OutputArchive archive;
  archive.write("big", torch::ones({4, 1 << 18}));  // 4 MiB through LibTorch's writer
  const std::string path = checkpoint_path(dir.string(), 200);
  rlimit saved{};
  REQUIRE(getrlimit(RLIMIT_FSIZE, &saved) == 0);
  auto previous_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = saved;
  small.rlim_cur = 1 << 20;
  REQUIRE(setrlimit(RLIMIT_FSIZE, &small) == 0);
  std::string message;
  try {
    write_checkpoint_file(path, [&](std::ostream& out) { archive.save_to(out); });
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous_handler);
  INFO(message);
  REQUIRE(message.find("ckpt-000000000200.utck.tmp") != std::string::npos);
  REQUIRE(message.find("File too large") != std::string::npos);
  REQUIRE_FALSE(fs::exists(path));
  REQUIRE_FALSE(fs::exists(path + ".tmp"));
  REQUIRE(read_checkpoint_file(old_path) == std::string(1000, 'x'));
}
