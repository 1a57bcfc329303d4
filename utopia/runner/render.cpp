#include "utopia/runner/render.h"

#include <fstream>
#include <sstream>

#include <fmt/format.h>

#include "envs/smacsim/smacsim.h"
#include "utopia/core/errors.h"
#include "utopia/core/file_io.h"

namespace utopia::runner {

namespace {

constexpr double kScale = 20.0;  // pixels per map unit
constexpr double kSize = envs::smacsim::kMapSize * kScale;

struct Frame {
  struct UnitState {
    float x, y, health_fraction;
    bool alive;
    int target;  // attacking or healing this unit, -1 for none
  };
  std::vector<UnitState> units;
};

double px(float x) { return x * kScale; }
double py(float y) { return kSize - y * kScale; }

// "a;b;c" for an SVG animate element.
template <typename F>
std::string values(const std::vector<Frame>& frames, F&& value) {
  std::string out;
  for (size_t f = 0; f < frames.size(); ++f) {
    if (f) out += ";";
    out += value(frames[f]);
  }
  return out;
}

}  // namespace

RenderResult render_episode(algos::Algorithm& algorithm, const envs::EnvMaker& make_env,
                            const RenderOptions& options, const std::string& path) {
  // The policy acts on the wrapped env (distractors included); the picture is drawn
  // from the smacsim world under the wrappers.
  auto env = make_env();
  const auto* world = dynamic_cast<const envs::smacsim::Smacsim*>(&env->innermost());
  if (!world) throw UserError("utopia render draws smacsim episodes only.");
  const envs::EnvSpec& spec = env->spec();
  env->reset(options.seed);
  std::vector<float> obs(static_cast<size_t>(spec.n_agents * spec.obs_dim));
  std::vector<uint8_t> avail(static_cast<size_t>(spec.n_agents * spec.n_actions));
  std::vector<int64_t> actions;
  std::vector<Frame> frames;
  auto snapshot = [&] {
    Frame f;
    for (const auto& u : world->units()) {
      int target = -1;
      if (u.alive && u.target >= 0 &&
          (u.order == envs::smacsim::Unit::kAttack || u.order == envs::smacsim::Unit::kHeal ||
           u.order == envs::smacsim::Unit::kAttackMove)) {
        const auto& t = world->units()[static_cast<size_t>(u.target)];
        float dx = t.x - u.x, dy = t.y - u.y;
        float gap = std::sqrt(dx * dx + dy * dy) - u.stats->radius - t.stats->radius;
        if (t.alive && gap <= u.stats->range + 0.05f) target = u.target;
      }
      f.units.push_back({u.x, u.y, u.health / u.stats->health, u.alive, target});
    }
    frames.push_back(std::move(f));
  };
  RenderResult result;
  algorithm.begin_episodes(1);
  snapshot();
  while (true) {
    env->write_obs(obs.data());
    env->write_avail_actions(avail.data());
    algorithm.act(obs.data(), avail.data(), 1, 0, /*explore=*/false, actions);
    envs::StepResult r = env->step(actions.data());
    result.episode_return += r.reward;
    ++result.steps;
    snapshot();
    if (r.terminated || r.truncated) {
      result.won = r.won;
      break;
    }
  }

  const double duration = options.seconds_per_step * static_cast<double>(frames.size());
  const bool still = options.still_frame >= 0;
  const size_t shown =
      still ? std::min(frames.size() - 1, static_cast<size_t>(options.still_frame)) : 0;
  auto animate = [&](const std::string& attribute, const std::string& vals) -> std::string {
    if (still) return "";
    return fmt::format(
        R"(<animate attributeName="{}" values="{}" dur="{:.2f}s" calcMode="linear" fill="freeze"/>)",
        attribute, vals, duration);
  };
  std::ostringstream svg;
  svg << fmt::format(
             R"(<svg xmlns="http://www.w3.org/2000/svg" width="{0}" height="{1}" viewBox="0 0 {0} {1}">)",
             kSize, kSize + 40)
      << "\n<rect width=\"100%\" height=\"100%\" fill=\"#222\"/>\n";
  const auto& map = world->map();
  for (const auto& cell : map.pathable)
    svg << fmt::format(R"(<rect x="{}" y="{}" width="{}" height="{}" fill="#cfc8b0"/>)",
                       px(static_cast<float>(cell.x_lo)), py(static_cast<float>(cell.y_hi)),
                       (cell.x_hi - cell.x_lo) * kScale, (cell.y_hi - cell.y_lo) * kScale)
        << "\n";
  const auto& units = world->units();
  for (size_t k = 0; k < units.size(); ++k) {  // attack lines under the units
    auto line_end = [&](const Frame& f, bool x) {
      const auto& s = f.units[k];
      const auto& t = s.target >= 0 ? f.units[static_cast<size_t>(s.target)] : s;
      return fmt::format("{:.1f}", x ? px(t.x) : py(t.y));
    };
    const Frame& at = frames[shown];
    svg << "<line stroke=\"" << (units[k].ally ? "#6cf" : "#f66") << "\" stroke-width=\"1.5\""
        << fmt::format(R"( x1="{:.1f}" y1="{:.1f}" x2="{}" y2="{}" opacity="{}">)",
                       px(at.units[k].x), py(at.units[k].y), line_end(at, true),
                       line_end(at, false), at.units[k].target >= 0 ? "0.8" : "0")
        << animate("x1",
                   values(frames,
                          [&](const Frame& f) { return fmt::format("{:.1f}", px(f.units[k].x)); }))
        << animate("y1",
                   values(frames,
                          [&](const Frame& f) { return fmt::format("{:.1f}", py(f.units[k].y)); }))
        << animate("x2", values(frames, [&](const Frame& f) { return line_end(f, true); }))
        << animate("y2", values(frames, [&](const Frame& f) { return line_end(f, false); }))
        << animate(
               "opacity",
               values(frames, [&](const Frame& f) { return f.units[k].target >= 0 ? "0.8" : "0"; }))
        << "</line>\n";
  }
  for (size_t k = 0; k < units.size(); ++k) {
    const auto& u = units[k];
    double r = u.stats->radius * kScale;
    auto cx =
        values(frames, [&](const Frame& f) { return fmt::format("{:.1f}", px(f.units[k].x)); });
    auto cy =
        values(frames, [&](const Frame& f) { return fmt::format("{:.1f}", py(f.units[k].y)); });
    auto alive = values(frames, [&](const Frame& f) { return f.units[k].alive ? "1" : "0.15"; });
    const auto& first = frames[shown].units[k];  // static attributes: the first (or still) frame
    svg << fmt::format(
               R"(<circle cx="{:.1f}" cy="{:.1f}" r="{:.1f}" fill="{}" stroke="#000" opacity="{}"><title>{} {}</title>)",
               px(first.x), py(first.y), r, u.ally ? "#2a6fdb" : "#d33", first.alive ? 1.0 : 0.15,
               u.ally ? "ally" : "enemy", u.stats->name)
        << animate("cx", cx) << animate("cy", cy) << animate("opacity", alive) << "</circle>\n";
    // Health bar above the unit.
    auto bar_x =
        values(frames, [&](const Frame& f) { return fmt::format("{:.1f}", px(f.units[k].x) - r); });
    auto bar_y = values(
        frames, [&](const Frame& f) { return fmt::format("{:.1f}", py(f.units[k].y) - r - 5); });
    auto width = values(frames, [&](const Frame& f) {
      return fmt::format("{:.1f}", f.units[k].alive ? 2 * r * f.units[k].health_fraction : 0.0);
    });
    svg << fmt::format(R"(<rect x="{:.1f}" y="{:.1f}" width="{:.1f}" height="3" fill="#4f4">)",
                       px(first.x) - r, py(first.y) - r - 5,
                       first.alive ? 2 * r * first.health_fraction : 0.0)
        << animate("x", bar_x) << animate("y", bar_y) << animate("width", width) << "</rect>\n";
  }
  std::string outcome = result.won ? "won" : "not won";
  if (still) outcome += fmt::format(" (still after step {})", shown);
  svg << fmt::format(
             R"(<text x="8" y="{}" fill="#eee" font-family="monospace" font-size="16">smacsim {}: {} steps, return {:.2f}, {}</text>)",
             kSize + 26, map.name, result.steps, result.episode_return, outcome)
      << "\n</svg>\n";
  write_file_atomically(path, svg.str());
  return result;
}

}  // namespace utopia::runner
