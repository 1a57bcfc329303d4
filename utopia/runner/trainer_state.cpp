#include "utopia/runner/trainer_state.h"

#include <fmt/format.h>

namespace utopia::runner {

using nlohmann::json;

namespace {
json optional_json(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
std::optional<double> optional_of(const json& v) {
  return v.is_null() ? std::nullopt : std::optional<double>(v.get<double>());
}
}  // namespace

void OpenRow::add_episode(const envs::EpisodeStats& e) {
  return_sum += e.episode_return;
  length_sum += e.length;
  wins += e.won ? 1 : 0;
  episodes += 1;
}

void OpenRow::add_update(const MetricRow& row) {
  for (const auto& [name, value] : row) {
    auto& [sum, count] = algo[name];
    sum += value;
    count += 1;
  }
}

void OpenRow::merge(const OpenRow& other) {
  return_sum += other.return_sum;
  length_sum += other.length_sum;
  wins += other.wins;
  episodes += other.episodes;
  for (const auto& [name, sc] : other.algo) {
    auto& [sum, count] = algo[name];
    sum += sc.first;
    count += sc.second;
  }
}

json OpenRow::to_json() const {
  json a = json::object();
  for (const auto& [name, sc] : algo) a[name] = {sc.first, sc.second};
  return {{"return_sum", return_sum},
          {"length_sum", length_sum},
          {"wins", wins},
          {"episodes", episodes},
          {"algo", a}};
}

OpenRow OpenRow::from_json(const json& j) {
  OpenRow r;
  if (j.empty()) return r;
  r.return_sum = j.at("return_sum");
  r.length_sum = j.at("length_sum");
  r.wins = j.at("wins");
  r.episodes = j.at("episodes");
  for (auto it = j.at("algo").begin(); it != j.at("algo").end(); ++it)
    r.algo[it.key()] = {(*it)[0].get<double>(), (*it)[1].get<double>()};
  return r;
}

std::string EvalRecord::describe() const {
  std::string s = fmt::format("return {:.2f} ± {:.2f}", return_mean, return_std);
  if (win_rate) s += fmt::format(", win rate {:.2f}", *win_rate);
  if (end_step_mean) s += fmt::format(", end step {:.2f}", *end_step_mean);
  return s;
}

json EvalRecord::to_json() const {
  return {{"env_steps", env_steps},
          {"episodes", episodes},
          {"return_mean", return_mean},
          {"return_std", return_std},
          {"win_rate", optional_json(win_rate)},
          {"end_step_mean", optional_json(end_step_mean)}};
}

EvalRecord EvalRecord::from_json(const json& j) {
  EvalRecord e;
  e.env_steps = j.at("env_steps").get<int64_t>();
  e.episodes = j.at("episodes").get<int>();
  e.return_mean = j.at("return_mean").get<double>();
  e.return_std = j.at("return_std").get<double>();
  e.win_rate = optional_of(j.at("win_rate"));
  e.end_step_mean = optional_of(j.at("end_step_mean"));
  return e;
}

json TrainerState::to_json() const {
  json j = {{"env_steps", env_steps},
            {"episodes", episodes},
            {"updates", updates},
            {"metrics_rows", metrics_rows},
            {"next_eval", eval.next},
            {"next_log", log.next},
            {"next_checkpoint", checkpoint.next},
            {"wall_seconds", wall_seconds},
            {"episode_counters", episode_counters},
            {"open_row", open_row.to_json()},
            {"last_eval", last_eval ? last_eval->to_json() : json(nullptr)},
            {"best_eval", best_eval ? json{{"return_mean", best_eval->return_mean},
                                           {"env_steps", best_eval->env_steps}}
                                    : json(nullptr)}};
  if (world_size > 1) j["world_size"] = world_size;  // one process: as before
  return j;
}

TrainerState TrainerState::from_json(const json& j) {
  TrainerState s;
  s.env_steps = j.at("env_steps").get<int64_t>();
  s.episodes = j.at("episodes").get<int64_t>();
  s.updates = j.at("updates").get<int64_t>();
  s.metrics_rows = j.at("metrics_rows").get<int64_t>();
  s.world_size = j.value("world_size", 1);
  s.eval.next = j.at("next_eval").get<int64_t>();
  s.log.next = j.at("next_log").get<int64_t>();
  s.checkpoint.next = j.at("next_checkpoint").get<int64_t>();
  s.wall_seconds = j.at("wall_seconds").get<double>();
  s.episode_counters = j.at("episode_counters").get<std::vector<int64_t>>();
  s.open_row = OpenRow::from_json(j.at("open_row"));
  if (!j.at("last_eval").is_null()) s.last_eval = EvalRecord::from_json(j.at("last_eval"));
  if (const json& b = j.at("best_eval"); !b.is_null())
    s.best_eval = BestEval{b.at("return_mean").get<double>(), b.at("env_steps").get<int64_t>()};
  return s;
}

}  // namespace utopia::runner
