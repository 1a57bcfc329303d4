#include "envs/smacsim/smacsim.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "utopia/core/config.h"

namespace utopia::envs::smacsim {

namespace {

constexpr int kNoop = 0, kStopAction = 1, kNorth = 2, kSouth = 3, kEast = 4, kWest = 5;
constexpr int kActionsNoAttack = 6;
constexpr float kMoveAmount = 2.0f;    // SMAC move_amount
constexpr float kShootRange = 6.0f;    // SMAC unit_shoot_range: attack availability
constexpr float kSightRange = 9.0f;    // SMAC unit_sight_range: observation
constexpr float kMinScanRange = 5.0f;  // enemy auto-acquire range (edge to edge)
constexpr float kColossusBeamHalfWidth = 0.3f;
constexpr float kMinDamage = 0.5f;  // SC2: armor never lowers a hit below 0.5
constexpr float kPi = 3.14159265358979f;

// Ground-only weapons cannot hit air units (the medivac).
bool can_hit(const Unit& attacker, const Unit& target) {
  if (!target.stats->is_air) return true;
  switch (attacker.type) {
    case UnitType::kMarine:
    case UnitType::kStalker:
    case UnitType::kHydralisk:
      return true;
    default:
      return false;
  }
}

}  // namespace

SmacsimOptions parse_smacsim_options(ConfigReader& c) {
  SmacsimOptions o;
  o.map = c.choice("map", o.map, map_names());
  o.episode_limit = static_cast<int>(c.integer("episode_limit", o.episode_limit, 0, 100000));
  o.continuing_episode = c.flag("continuing_episode", o.continuing_episode);
  o.obs_all_health = c.flag("obs_all_health", o.obs_all_health);
  o.obs_own_health = c.flag("obs_own_health", o.obs_own_health);
  o.obs_last_action = c.flag("obs_last_action", o.obs_last_action);
  o.obs_timestep_number = c.flag("obs_timestep_number", o.obs_timestep_number);
  o.obs_instead_of_state = c.flag("obs_instead_of_state", o.obs_instead_of_state);
  o.state_last_action = c.flag("state_last_action", o.state_last_action);
  o.state_timestep_number = c.flag("state_timestep_number", o.state_timestep_number);
  o.reward_sparse = c.flag("reward_sparse", o.reward_sparse);
  o.reward_only_positive = c.flag("reward_only_positive", o.reward_only_positive);
  o.reward_death_value = c.real("reward_death_value", o.reward_death_value, 0.0);
  o.reward_win = c.real("reward_win", o.reward_win, 0.0);
  o.reward_defeat = c.real("reward_defeat", o.reward_defeat);
  o.reward_negative_scale = c.real("reward_negative_scale", o.reward_negative_scale, 0.0);
  o.reward_scale = c.flag("reward_scale", o.reward_scale);
  o.reward_scale_rate = c.real("reward_scale_rate", o.reward_scale_rate, 1e-6);
  o.heuristic_ai = c.flag("heuristic_ai", o.heuristic_ai);
  o.target_switch_delay_loops =
      static_cast<int>(c.integer("target_switch_delay_loops", o.target_switch_delay_loops, 0, 64));
  o.heuristic_rest = c.flag("heuristic_rest", o.heuristic_rest);
  o.cooldown_jitter_loops =
      static_cast<int>(c.integer("cooldown_jitter_loops", o.cooldown_jitter_loops, 0, 16));
  o.spawn_jitter = static_cast<float>(c.real("spawn_jitter", o.spawn_jitter, 0.0, 4.0));
  return o;
}

Smacsim::Smacsim(SmacsimOptions options) : options_(std::move(options)) {
  map_ = &map_by_name(options_.map);
  pathing_ = pathing_grid(*map_);
  for (int x = 0; x < kMapSize; ++x)
    for (int y = 0; y < kMapSize; ++y)
      padded_pathing_[static_cast<size_t>((x + kBorder) * kPaddedSize + y + kBorder)] =
          pathing_[static_cast<size_t>(x * kMapSize + y)];
  n_agents_ = map_->n_agents();
  n_enemies_ = map_->n_enemies();
  n_actions_ = kActionsNoAttack + n_enemies_;
  episode_limit_ = options_.episode_limit > 0 ? options_.episode_limit : map_->episode_limit;
  ally_shields_ = map_->ally_race == Race::kProtoss;
  enemy_shields_ = map_->enemy_race == Race::kProtoss;
  const int bits = map_->unit_type_bits;
  enemy_feats_ = 4 + bits + (options_.obs_all_health ? 1 + (enemy_shields_ ? 1 : 0) : 0);
  ally_feats_ = 4 + bits + (options_.obs_all_health ? 1 + (ally_shields_ ? 1 : 0) : 0) +
                (options_.obs_last_action ? n_actions_ : 0);
  own_feats_ = bits + (options_.obs_own_health ? 1 + (ally_shields_ ? 1 : 0) : 0);
  // SMAC's max_reward: every enemy killed from full health and shield, plus the win.
  mmm_rules_ = map_->map_type == "MMM";
  max_reward_ = n_enemies_ * options_.reward_death_value + options_.reward_win;
  for (const auto& g : map_->enemies)
    max_reward_ += g.count * (stats_of(g.type).health + stats_of(g.type).shield);
  for (const auto* side : {&map_->allies, &map_->enemies})
    for (const auto& g : *side)
      largest_contact_ = std::max(largest_contact_, 2 * stats_of(g.type).radius);
  build_spec();
  reset(0);
}

void Smacsim::build_spec() {
  spec_.name = "smacsim";
  spec_.n_agents = n_agents_;
  spec_.n_actions = n_actions_;
  spec_.episode_limit = episode_limit_;
  spec_.reports_win = true;
  const int bits = map_->unit_type_bits;
  auto& f = spec_.obs_features;
  for (const char* d : {"north", "south", "east", "west"}) f.push_back(std::string("move_") + d);
  for (int j = 0; j < n_enemies_; ++j) {
    std::string p = fmt::format("enemy{}_", j);
    for (const char* n : {"attackable", "dist", "dx", "dy"}) f.push_back(p + n);
    if (options_.obs_all_health) {
      f.push_back(p + "health");
      if (enemy_shields_) f.push_back(p + "shield");
    }
    for (int b = 0; b < bits; ++b) f.push_back(p + fmt::format("type{}", b));
  }
  for (int k = 0; k < n_agents_ - 1; ++k) {
    std::string p = fmt::format("ally{}_", k);
    for (const char* n : {"visible", "dist", "dx", "dy"}) f.push_back(p + n);
    if (options_.obs_all_health) {
      f.push_back(p + "health");
      if (ally_shields_) f.push_back(p + "shield");
    }
    for (int b = 0; b < bits; ++b) f.push_back(p + fmt::format("type{}", b));
    if (options_.obs_last_action)
      for (int a = 0; a < n_actions_; ++a) f.push_back(p + fmt::format("last_action{}", a));
  }
  if (options_.obs_own_health) {
    f.push_back("own_health");
    if (ally_shields_) f.push_back("own_shield");
  }
  for (int b = 0; b < bits; ++b) f.push_back(fmt::format("own_type{}", b));
  if (options_.obs_timestep_number) f.push_back("timestep");
  spec_.obs_dim = static_cast<int>(f.size());

  auto& s = spec_.state_features;
  if (options_.obs_instead_of_state) {
    for (int i = 0; i < n_agents_; ++i)
      for (const auto& name : f) s.push_back(fmt::format("agent{}_{}", i, name));
  } else {
    for (int i = 0; i < n_agents_; ++i) {
      std::string p = fmt::format("ally{}_", i);
      for (const char* n : {"health", "cooldown", "x", "y"}) s.push_back(p + n);
      if (ally_shields_) s.push_back(p + "shield");
      for (int b = 0; b < bits; ++b) s.push_back(p + fmt::format("type{}", b));
    }
    for (int j = 0; j < n_enemies_; ++j) {
      std::string p = fmt::format("enemy{}_", j);
      for (const char* n : {"health", "x", "y"}) s.push_back(p + n);
      if (enemy_shields_) s.push_back(p + "shield");
      for (int b = 0; b < bits; ++b) s.push_back(p + fmt::format("type{}", b));
    }
    if (options_.state_last_action)
      for (int i = 0; i < n_agents_; ++i)
        for (int a = 0; a < n_actions_; ++a)
          s.push_back(fmt::format("agent{}_last_action{}", i, a));
    if (options_.state_timestep_number) s.push_back("timestep");
  }
  spec_.state_dim = static_cast<int>(s.size());

  spec_.agent_unit_types.clear();
  std::vector<UnitType> ally_types;
  for (const auto& g : map_->allies)
    for (int n = 0; n < g.count; ++n) ally_types.push_back(g.type);
  std::stable_sort(ally_types.begin(), ally_types.end(), [&](UnitType a, UnitType b) {
    return unit_type_index(map_->map_type, a, true) < unit_type_index(map_->map_type, b, true);
  });
  for (UnitType t : ally_types) spec_.agent_unit_types.push_back(stats_of(t).name);
}

bool Smacsim::pathable(float x, float y) const {
  const float limit = static_cast<float>(kMapSize + kBorder);
  if (!(x >= -kBorder && y >= -kBorder && x < limit && y < limit)) return false;
  return pathable_near(x, y);  // the same cells as the loops' tests, to the last bit
}

void Smacsim::spawn() {
  units_.clear();
  auto place_group = [&](const std::vector<SpawnGroup>& groups, bool ally) {
    // All groups at one point share one square grid (SC2 packs units around the point).
    std::vector<std::pair<float, float>> points;
    for (const auto& g : groups) {
      bool shared = false;
      for (auto& p : points) shared |= (p.first == g.x && p.second == g.y);
      if (!shared) points.emplace_back(g.x, g.y);
    }
    for (const auto& [px, py] : points) {
      std::vector<UnitType> roster;
      for (const auto& g : groups)
        if (g.x == px && g.y == py)
          for (int n = 0; n < g.count; ++n) roster.push_back(g.type);
      const int n = static_cast<int>(roster.size());
      float spacing = 0;
      for (UnitType t : roster) spacing = std::max(spacing, 2 * stats_of(t).radius + 0.1f);
      // SC2 packs units created at a point in rings around it: a hexagonal packing,
      // filled ring by ring (allies mirrored so both armies face each other alike).
      std::vector<std::pair<float, float>> slots = {{0.0f, 0.0f}};
      for (int ring = 1; static_cast<int>(slots.size()) < n; ++ring)
        for (int side = 0; side < 6; ++side) {
          const float a0 = kPi / 3 * static_cast<float>(side),
                      a1 = kPi / 3 * static_cast<float>(side + 1);
          for (int j = 0; j < ring; ++j) {
            float f = static_cast<float>(j) / static_cast<float>(ring);
            float cx = (1 - f) * std::cos(a0) + f * std::cos(a1),
                  cy = (1 - f) * std::sin(a0) + f * std::sin(a1);
            slots.emplace_back(cx * spacing * static_cast<float>(ring),
                               cy * spacing * static_cast<float>(ring));
          }
        }
      for (int k = 0; k < n; ++k) {
        const UnitStats& s = stats_of(roster[static_cast<size_t>(k)]);
        float x = px + slots[static_cast<size_t>(k)].first * (ally ? -1.0f : 1.0f);
        float y = py + slots[static_cast<size_t>(k)].second;
        if (options_.spawn_jitter > 0) {
          x += rng_.uniform(-options_.spawn_jitter, options_.spawn_jitter);
          y += rng_.uniform(-options_.spawn_jitter, options_.spawn_jitter);
        }
        if (!s.is_air && !pathable(x, y)) {  // pull onto the nearest pathable cell
          float best = 1e9f, bx = px, by = py;
          for (int cx = 0; cx < kMapSize; ++cx)
            for (int cy = 0; cy < kMapSize; ++cy) {
              if (!pathing_[static_cast<size_t>(cx * kMapSize + cy)]) continue;
              float ux = std::clamp(x, cx + 0.05f, cx + 0.95f),
                    uy = std::clamp(y, cy + 0.05f, cy + 0.95f);
              float d = (ux - x) * (ux - x) + (uy - y) * (uy - y);
              if (d < best) best = d, bx = ux, by = uy;
            }
          x = bx, y = by;
        }
        Unit u{};
        u.type = roster[static_cast<size_t>(k)];
        u.stats = &s;
        u.ally = ally;
        u.type_index =
            map_->unit_type_bits > 0 ? unit_type_index(map_->map_type, u.type, ally) : -1;
        u.x = x;
        u.y = y;
        u.health = s.health;
        u.shield = s.shield;
        u.energy = s.heals ? kStartEnergy : 0;
        u.cooldown = 0;
        u.loops_since_damage = 1e6f;
        u.alive = true;
        u.order = Unit::kIdle;
        u.target = -1;
        u.last_attacker = -1;
        units_.push_back(u);
      }
    }
  };
  place_group(map_->allies, true);
  // SMAC orders allies by (unit type, x, y); enemies keep the raw (creation) order.
  std::stable_sort(units_.begin(), units_.end(), [](const Unit& a, const Unit& b) {
    if (a.type_index != b.type_index) return a.type_index < b.type_index;
    if (a.x != b.x) return a.x < b.x;
    return a.y < b.y;
  });
  place_group(map_->enemies, false);
  // A group order to a far point keeps the group's shape (SC2's "magic box"): each
  // unit heads for the point plus its offset from the group's centre.
  float centre_x = 0, centre_y = 0;
  for (int i = n_agents_; i < static_cast<int>(units_.size()); ++i)
    centre_x += units_[static_cast<size_t>(i)].x, centre_y += units_[static_cast<size_t>(i)].y;
  centre_x /= static_cast<float>(n_enemies_);
  centre_y /= static_cast<float>(n_enemies_);
  for (int i = n_agents_; i < static_cast<int>(units_.size()); ++i) {
    Unit& e = units_[static_cast<size_t>(i)];
    switch (map_->enemy_order) {
      case EnemyOrder::kAttackMove:
      case EnemyOrder::kAttackAlliedGroup:
        e.order = Unit::kAttackMove;
        e.goal_x = map_->attack_x + (e.x - centre_x);
        e.goal_y = map_->attack_y + (e.y - centre_y);
        break;
      case EnemyOrder::kHold:  // a static defence: fires at whatever enters its range
        e.order = Unit::kAttackMove;
        e.goal_x = e.x;
        e.goal_y = e.y;
        break;
    }
  }
}

void Smacsim::reset(uint64_t seed) {
  rng_.seed(seed);
  // The layout is the same every episode unless it is jittered: lay it out once.
  if (options_.spawn_jitter > 0 || spawn_template_.empty()) {
    spawn();
    if (options_.spawn_jitter <= 0) spawn_template_ = units_;
  } else {
    units_ = spawn_template_;
  }
  const size_t n = units_.size();
  previous_hp_.assign(n, 0.0f);
  death_counted_.assign(n, 0);
  last_actions_.assign(static_cast<size_t>(n_agents_), -1);  // SMAC: no last action yet
  heuristic_targets_.assign(static_cast<size_t>(n_agents_), -1);
  move_x_.assign(n, 0.0f);
  move_y_.assign(n, 0.0f);
  moved_.assign(n, 0);
  avail_.assign(static_cast<size_t>(n_agents_ * n_actions_), 0);
  avail_dirty_ = true;
  t_ = 0;
  ended_ = false;
}

float Smacsim::gap(const Unit& a, const Unit& b) const {
  float dx = a.x - b.x, dy = a.y - b.y;  // not std::hypot: it is several times slower
  return std::sqrt(dx * dx + dy * dy) - a.stats->radius - b.stats->radius;
}

bool Smacsim::within(const Unit& a, const Unit& b, float reach) const {
  float dx = a.x - b.x, dy = a.y - b.y, r = reach + a.stats->radius + b.stats->radius;
  return dx * dx + dy * dy <= r * r;  // gap(a, b) <= reach, without the square root
}

bool Smacsim::can_move(const Unit& u, int direction) const {
  const float m = kMoveAmount / 2;  // SMAC checks half the move amount ahead
  float x = u.x, y = u.y;
  if (direction == kNorth) y += m;
  if (direction == kSouth) y -= m;
  if (direction == kEast) x += m;
  if (direction == kWest) x -= m;
  if (u.stats->is_air) return x >= 0 && y >= 0 && x < kMapSize && y < kMapSize;
  return pathable_near(x, y);
}

void Smacsim::update_avail() const {
  if (!avail_dirty_) return;
  avail_dirty_ = false;
  std::fill(avail_.begin(), avail_.end(), uint8_t{0});
  for (int i = 0; i < n_agents_; ++i) {
    uint8_t* row = avail_.data() + static_cast<size_t>(i * n_actions_);
    const Unit& u = units_[static_cast<size_t>(i)];
    if (!u.alive) {
      row[kNoop] = 1;
      continue;
    }
    row[kStopAction] = 1;
    for (int d = kNorth; d <= kWest; ++d) row[d] = can_move(u, d) ? 1 : 0;
    const float range2 = kShootRange * kShootRange;
    if (u.stats->heals) {
      for (int j = 0; j < n_agents_; ++j) {
        const Unit& t = units_[static_cast<size_t>(j)];
        if (!t.alive || t.stats->heals) continue;
        float dx = t.x - u.x, dy = t.y - u.y;
        if (dx * dx + dy * dy <= range2) row[kActionsNoAttack + j] = 1;
      }
    } else {
      for (int j = 0; j < n_enemies_; ++j) {
        const Unit& t = units_[static_cast<size_t>(n_agents_ + j)];
        if (!t.alive) continue;
        float dx = t.x - u.x, dy = t.y - u.y;
        if (dx * dx + dy * dy <= range2) row[kActionsNoAttack + j] = 1;
      }
    }
  }
}

void Smacsim::write_avail_actions(uint8_t* out) const {
  update_avail();
  std::copy(avail_.begin(), avail_.end(), out);
}

void Smacsim::move_towards(int i, float gx, float gy, float stop_distance) {
  const Unit& u = units_[static_cast<size_t>(i)];
  float dx = gx - u.x, dy = gy - u.y;
  float d = std::sqrt(dx * dx + dy * dy);
  float step = u.stats->speed * kLoopSeconds;
  float travel = std::min(step, d - stop_distance);
  if (travel <= 1e-6f || d <= 1e-6f) return;
  const float scale = travel / d;  // one division: this runs for every moving unit every loop
  move_x_[static_cast<size_t>(i)] = dx * scale;
  move_y_[static_cast<size_t>(i)] = dy * scale;
}

void Smacsim::fire(int i, int target) {
  Unit& u = units_[static_cast<size_t>(i)];
  const UnitStats& s = *u.stats;
  auto per_hit = [&](const Unit& v) {
    return s.damage + ((v.stats->attributes & s.bonus_against) ? s.bonus_damage : 0.0f);
  };
  const int n = static_cast<int>(units_.size());
  if (s.suicide) {  // baneling: area damage around itself, then it is gone
    for (int k = 0; k < n; ++k) {
      const Unit& v = units_[static_cast<size_t>(k)];
      if (!v.alive || v.ally == u.ally || v.stats->is_air) continue;
      float reach = s.splash_radius + v.stats->radius;
      float dx = v.x - u.x, dy = v.y - u.y;
      if (dx * dx + dy * dy <= reach * reach) hits_.push_back({k, per_hit(v), 1, i});
    }
    u.health = 0;
    return;
  }
  const Unit& t = units_[static_cast<size_t>(target)];
  hits_.push_back({target, per_hit(t), s.attacks, i});
  if (s.splash_radius > 0) {  // colossus: a beam across the target, perpendicular to the shot
    float dx = t.x - u.x, dy = t.y - u.y, d = std::max(1e-6f, std::sqrt(dx * dx + dy * dy));
    float ux = dx / d, uy = dy / d;  // along the shot; the beam runs along (-uy, ux)
    for (int k = 0; k < n; ++k) {
      const Unit& v = units_[static_cast<size_t>(k)];
      if (k == target || !v.alive || v.ally == u.ally || v.stats->is_air) continue;
      float rx = v.x - t.x, ry = v.y - t.y;
      float along_beam = std::abs(-uy * rx + ux * ry), across = std::abs(ux * rx + uy * ry);
      if (along_beam <= s.splash_radius + v.stats->radius &&
          across <= kColossusBeamHalfWidth + v.stats->radius)
        hits_.push_back({k, per_hit(v), s.attacks, i});
    }
  }
  u.cooldown = s.cooldown_loops;
  if (options_.cooldown_jitter_loops > 0)  // SC2's random delay: -1/16 s to +jitter/16 s
    u.cooldown += rng_.uniform(-1.0f, static_cast<float>(options_.cooldown_jitter_loops));
}

void Smacsim::deal_damage(int target, float amount, int hits, int attacker) {
  Unit& v = units_[static_cast<size_t>(target)];
  for (int h = 0; h < hits; ++h) {
    float rest = amount;
    if (v.shield > 0) {  // shields absorb first, without armor
      float absorbed = std::min(v.shield, rest);
      v.shield -= absorbed;
      rest -= absorbed;
    }
    if (rest > 0) v.health -= std::max(rest - v.stats->armor, kMinDamage);
  }
  v.loops_since_damage = 0;
  v.last_attacker = attacker;
}

void Smacsim::heal(int i) {
  Unit& u = units_[static_cast<size_t>(i)];
  if (u.target < 0) return;
  Unit& t = units_[static_cast<size_t>(u.target)];
  if (!t.alive || t.health <= 0) {  // health 0: dies at the end of this loop
    u.target = -1;
    u.order = Unit::kIdle;
    return;
  }
  if (!within(u, t, u.stats->range)) {
    move_towards(i, t.x, t.y, u.stats->radius + t.stats->radius + u.stats->range * 0.9f);
    return;
  }
  float amount = std::min(
      {kHealPerSecond * kLoopSeconds, t.stats->health - t.health, u.energy * kHealthPerEnergy});
  if (amount <= 0) return;
  t.health += amount;
  u.energy -= amount / kHealthPerEnergy;
}

void Smacsim::act(int i) {
  Unit& u = units_[static_cast<size_t>(i)];
  switch (u.order) {
    case Unit::kIdle:
    case Unit::kStop:
      return;
    case Unit::kMove:
      move_towards(i, u.goal_x, u.goal_y, 0.0f);
      return;
    case Unit::kHeal:
      heal(i);
      return;
    case Unit::kAttack:
    case Unit::kAttackMove: {
      if (u.target >= 0 && !units_[static_cast<size_t>(u.target)].alive) {
        u.target = -1;
        if (u.order == Unit::kAttack) u.order = Unit::kIdle;
      }
      if (u.target < 0) {
        if (u.order == Unit::kAttackMove) move_towards(i, u.goal_x, u.goal_y, 0.0f);
        return;
      }
      const Unit& t = units_[static_cast<size_t>(u.target)];
      if (within(u, t, u.stats->range) && can_hit(u, t)) {
        if (u.cooldown <= 0) fire(i, u.target);
      } else if (u.stats->speed > 0) {
        move_towards(i, t.x, t.y, u.stats->radius + t.stats->radius + u.stats->range * 0.95f);
      }
      return;
    }
  }
}

void Smacsim::enemy_ai(int i) {
  const int previous = units_[static_cast<size_t>(i)].target;
  choose_enemy_target(i);
  Unit& u = units_[static_cast<size_t>(i)];
  if (u.target >= 0 && u.target != previous) delay_first_shot(u);
}

void Smacsim::delay_first_shot(Unit& u) const {
  // A new target means the attack's wind-up again before the first shot.
  if (options_.target_switch_delay_loops > 0)
    u.cooldown = std::max(u.cooldown, static_cast<float>(options_.target_switch_delay_loops));
}

void Smacsim::choose_enemy_target(int i) {
  Unit& u = units_[static_cast<size_t>(i)];
  if (u.stats->heals) {  // enemy medivac: heal the most damaged friend, else follow the army
    int best = -1;
    float best_fraction = 1.0f;
    float cx = 0, cy = 0;
    int count = 0;
    for (int k = n_agents_; k < static_cast<int>(units_.size()); ++k) {
      const Unit& v = units_[static_cast<size_t>(k)];
      if (!v.alive || v.health <= 0 || v.stats->heals) continue;
      cx += v.x, cy += v.y, ++count;
      float fraction = v.health / v.stats->health;
      if (fraction < best_fraction && gap(u, v) <= u.stats->range + 4.0f)
        best_fraction = fraction, best = k;
    }
    if (best >= 0) {
      u.order = Unit::kHeal;
      u.target = best;
    } else if (count > 0) {
      u.order = Unit::kMove;
      u.goal_x = cx / static_cast<float>(count);
      u.goal_y = cy / static_cast<float>(count);
    }
    return;
  }
  if (u.order != Unit::kAttackMove && u.order != Unit::kIdle) return;
  // Keep the current target while it lives, stays in sight and is in range; a target
  // out of range gives way to any unit in range (the attacker first), as SC2's
  // auto-acquire does, so melee units flow around a blocked target.
  if (u.target >= 0) {
    const Unit& t = units_[static_cast<size_t>(u.target)];
    if (!t.alive || !within(u, t, u.stats->sight)) {
      u.target = -1;
    } else if (!within(u, t, u.stats->range)) {
      int in_range = -1;
      if (u.last_attacker >= 0) {
        const Unit& a = units_[static_cast<size_t>(u.last_attacker)];
        if (a.alive && can_hit(u, a) && within(u, a, u.stats->range)) in_range = u.last_attacker;
      }
      for (int k = 0; k < n_agents_ && in_range < 0; ++k) {
        const Unit& v = units_[static_cast<size_t>(k)];
        if (v.alive && can_hit(u, v) && within(u, v, u.stats->range)) in_range = k;
      }
      if (in_range >= 0) u.target = in_range;
    }
    if (u.target >= 0) return;
  }
  const bool global = map_->enemy_order == EnemyOrder::kAttackAlliedGroup;
  const float scan = u.stats->speed > 0 ? std::max(kMinScanRange, u.stats->range) : u.stats->range;
  int best = -1;
  float best_gap = 1e9f;
  bool best_is_combat = false;
  for (int k = 0; k < n_agents_; ++k) {
    const Unit& v = units_[static_cast<size_t>(k)];
    if (!v.alive || !can_hit(u, v)) continue;
    // Most loops find no ally in reach: rule them out without the square root.
    if (!global && !within(u, v, scan) && !(u.last_attacker == k && within(u, v, u.stats->sight)))
      continue;
    float g = gap(u, v);
    bool combat = !v.stats->heals;  // SC2 target priority: combat units before medivacs
    if (best < 0 || (combat && !best_is_combat) || (combat == best_is_combat && g < best_gap))
      best = k, best_gap = g, best_is_combat = combat;
  }
  u.target = best;
}

void Smacsim::separate() {
  // Only pairs with a unit that moved this loop can have come to overlap.
  const int n = static_cast<int>(units_.size());
  for (int i = 0; i < n; ++i) {
    Unit& a = units_[static_cast<size_t>(i)];
    if (!a.alive) continue;
    const bool a_moved = moved_[static_cast<size_t>(i)] != 0;
    for (int j = i + 1; j < n; ++j) {
      Unit& b = units_[static_cast<size_t>(j)];
      // Most pairs are far apart along x: reject them before reading anything else.
      if (std::abs(b.x - a.x) >= largest_contact_) continue;
      if (!b.alive || (!a_moved && !moved_[static_cast<size_t>(j)]) ||
          a.stats->is_air != b.stats->is_air)
        continue;
      float dx = b.x - a.x, dy = b.y - a.y;
      float rr = a.stats->radius + b.stats->radius;
      float d2 = dx * dx + dy * dy;
      if (d2 >= rr * rr) continue;
      float d = std::sqrt(d2);
      float nx = 1.0f, ny = 0.0f;
      if (d > 1e-6f) nx = dx / d, ny = dy / d;
      float overlap = rr - d;
      bool a_moves = a.stats->speed > 0, b_moves = b.stats->speed > 0;
      float share_a = a_moves ? (b_moves ? 0.5f : 1.0f) : 0.0f;
      float share_b = b_moves ? (a_moves ? 0.5f : 1.0f) : 0.0f;
      float ax = a.x - nx * overlap * share_a, ay = a.y - ny * overlap * share_a;
      float bx = b.x + nx * overlap * share_b, by = b.y + ny * overlap * share_b;
      if (share_a > 0 && (a.stats->is_air || pathable_near(ax, ay))) a.x = ax, a.y = ay;
      if (share_b > 0 && (b.stats->is_air || pathable_near(bx, by))) b.x = bx, b.y = by;
    }
  }
}

void Smacsim::regenerate(Unit& u) {
  u.cooldown = std::max(0.0f, u.cooldown - 1.0f);
  u.loops_since_damage += 1.0f;
  const UnitStats& s = *u.stats;
  if (s.shield > 0 && u.loops_since_damage >= kShieldRegenDelaySeconds * kLoopsPerSecond)
    u.shield = std::min(s.shield, u.shield + kShieldRegenPerSecond * kLoopSeconds);
  if (s.hp_regen > 0) u.health = std::min(s.health, u.health + s.hp_regen * kLoopSeconds);
  if (s.heals) u.energy = std::min(kMaxEnergy, u.energy + kEnergyRegenPerSecond * kLoopSeconds);
}

void Smacsim::run_loop() {
  const int n = static_cast<int>(units_.size());
  hits_.clear();  // move_x_, move_y_ are zero here: the move pass below clears them
  for (int i = n_agents_; i < n; ++i)
    if (units_[static_cast<size_t>(i)].alive) enemy_ai(i);
  // Decisions see the positions at the start of the loop; then everything lands at once.
  for (int i = 0; i < n; ++i)
    if (units_[static_cast<size_t>(i)].alive) act(i);
  for (int i = 0; i < n; ++i) {
    float mx = move_x_[static_cast<size_t>(i)], my = move_y_[static_cast<size_t>(i)];
    moved_[static_cast<size_t>(i)] = mx != 0.0f || my != 0.0f;
    if (!moved_[static_cast<size_t>(i)]) continue;
    move_x_[static_cast<size_t>(i)] = move_y_[static_cast<size_t>(i)] = 0.0f;
    Unit& u = units_[static_cast<size_t>(i)];
    if (u.stats->is_air) {
      u.x = std::clamp(u.x + mx, 0.0f, kMapSize - 1e-3f);
      u.y = std::clamp(u.y + my, 0.0f, kMapSize - 1e-3f);
    } else if (pathable_near(u.x + mx, u.y + my)) {
      u.x += mx, u.y += my;
    } else if (pathable_near(u.x + mx, u.y)) {
      u.x += mx;
    } else if (pathable_near(u.x, u.y + my)) {
      u.y += my;
    }
  }
  for (const Hit& h : hits_) deal_damage(h.target, h.per_hit, h.hits, h.attacker);
  // Deaths and regeneration in one pass: separation reads neither health nor cooldowns.
  for (Unit& u : units_) {
    if (!u.alive) continue;
    if (u.health <= 0) {
      u.alive = false;
      u.health = 0;
      u.shield = 0;
      u.order = Unit::kIdle;
      u.target = -1;
      continue;
    }
    regenerate(u);
  }
  separate();
}

bool Smacsim::only_medivacs_left(bool ally) const {
  if (!mmm_rules_) return false;
  if (ally) {
    for (int i = 0; i < n_agents_; ++i) {
      const Unit& u = units_[static_cast<size_t>(i)];
      if (u.alive && !u.stats->heals) return false;
    }
    return true;
  }
  int alive = 0;
  bool medivac = false;
  for (int i = n_agents_; i < static_cast<int>(units_.size()); ++i) {
    const Unit& u = units_[static_cast<size_t>(i)];
    if (u.alive) ++alive, medivac = u.stats->heals;
  }
  return alive == 1 && medivac;
}

int Smacsim::game_end_code() const {
  int allies = 0, enemies = 0;
  for (int i = 0; i < static_cast<int>(units_.size()); ++i)
    if (units_[static_cast<size_t>(i)].alive) (i < n_agents_ ? allies : enemies) += 1;
  if ((allies == 0 && enemies > 0) || only_medivacs_left(true)) return -1;
  if ((allies > 0 && enemies == 0) || only_medivacs_left(false)) return 1;
  if (allies == 0 && enemies == 0) return 0;
  return 2;
}

int64_t Smacsim::heuristic_order(int agent) {
  Unit& u = units_[static_cast<size_t>(agent)];
  int& target = heuristic_targets_[static_cast<size_t>(agent)];
  auto distance = [&](const Unit& v) {
    return std::sqrt((v.x - u.x) * (v.x - u.x) + (v.y - u.y) * (v.y - u.y));
  };
  if (u.stats->heals) {
    bool keep = target >= 0 && units_[static_cast<size_t>(target)].alive &&
                units_[static_cast<size_t>(target)].health <
                    units_[static_cast<size_t>(target)].stats->health;
    if (!keep) {
      target = -1;
      float best = 1e9f;
      for (int k = 0; k < n_agents_; ++k) {
        const Unit& v = units_[static_cast<size_t>(k)];
        if (v.stats->heals || !v.alive || v.health >= v.stats->health) continue;
        if (distance(v) < best) best = distance(v), target = k;
      }
    }
    if (target < 0) return kNoop;  // SMAC issues no command
  } else {
    if (target < 0 || !units_[static_cast<size_t>(target)].alive) {
      target = -1;
      float best = 1e9f;
      for (int k = n_agents_; k < static_cast<int>(units_.size()); ++k) {
        const Unit& v = units_[static_cast<size_t>(k)];
        if (!v.alive || (u.type == UnitType::kMarauder && v.stats->heals)) continue;
        if (distance(v) < best) best = distance(v), target = k;
      }
    }
    if (target < 0) return kNoop;
  }
  const Unit& t = units_[static_cast<size_t>(target)];
  const int64_t action = kActionsNoAttack + (u.stats->heals ? target : target - n_agents_);
  if (options_.heuristic_rest && !avail_[static_cast<size_t>(agent * n_actions_ + action)]) {
    float dx = t.x - u.x, dy = t.y - u.y;
    u.order = Unit::kMove;
    u.goal_x = u.x, u.goal_y = u.y;
    if (std::abs(dx) > std::abs(dy)) {
      u.goal_x += dx > 0 ? kMoveAmount : -kMoveAmount;
      return dx > 0 ? kEast : kWest;
    }
    u.goal_y += dy > 0 ? kMoveAmount : -kMoveAmount;
    return dy > 0 ? kNorth : kSouth;
  }
  if (!u.stats->heals && target != u.target) delay_first_shot(u);
  u.order = u.stats->heals ? Unit::kHeal : Unit::kAttack;
  u.target = target;
  return action;
}

StepResult Smacsim::step(const int64_t* actions) {
  if (ended_) throw std::logic_error("smacsim: step() after the episode ended; call reset()");
  update_avail();
  check_actions(*this, actions, avail_.data());
  for (int i = 0; i < n_agents_; ++i) {
    last_actions_[static_cast<size_t>(i)] = actions[i];
    Unit& u = units_[static_cast<size_t>(i)];
    if (!u.alive) continue;
    if (options_.heuristic_ai) {  // SMAC: the given actions are ignored
      last_actions_[static_cast<size_t>(i)] = heuristic_order(i);
      continue;
    }
    int64_t a = actions[i];
    if (a == kStopAction) {
      u.order = Unit::kStop;
      u.target = -1;
    } else if (a >= kNorth && a <= kWest) {
      u.order = Unit::kMove;
      u.target = -1;
      u.goal_x = u.x + (a == kEast ? kMoveAmount : a == kWest ? -kMoveAmount : 0.0f);
      u.goal_y = u.y + (a == kNorth ? kMoveAmount : a == kSouth ? -kMoveAmount : 0.0f);
    } else if (a >= kActionsNoAttack) {
      int j = static_cast<int>(a) - kActionsNoAttack;
      const int target = u.stats->heals ? j : n_agents_ + j;
      if (!u.stats->heals && target != u.target) delay_first_shot(u);
      u.order = u.stats->heals ? Unit::kHeal : Unit::kAttack;
      u.target = target;
    }
  }
  for (size_t k = 0; k < units_.size(); ++k) previous_hp_[k] = units_[k].health + units_[k].shield;
  for (int loop = 0; loop < kLoopsPerStep; ++loop) run_loop();
  ++t_;
  avail_dirty_ = true;

  // SMAC's reward_battle().
  double delta_enemy = 0, delta_ally = 0, delta_deaths = 0;
  const double neg = options_.reward_negative_scale;
  for (size_t k = 0; k < units_.size(); ++k) {
    const Unit& u = units_[k];
    if (death_counted_[k]) continue;
    double prev = previous_hp_[k];
    if (!u.alive) {
      death_counted_[k] = 1;
      if (u.ally) {
        if (!options_.reward_only_positive) delta_deaths -= options_.reward_death_value * neg;
        delta_ally += prev * neg;
      } else {
        delta_deaths += options_.reward_death_value;
        delta_enemy += prev;
      }
    } else if (u.ally) {
      delta_ally += neg * (prev - u.health - u.shield);
    } else {
      delta_enemy += prev - u.health - u.shield;
    }
  }
  double reward = options_.reward_only_positive ? std::abs(delta_enemy + delta_deaths)
                                                : delta_enemy + delta_deaths - delta_ally;
  StepResult r;
  int code = game_end_code();
  if (code != 2) {
    r.terminated = true;
    r.won = code == 1;
    if (code == 1) reward += options_.reward_win;
    if (code == -1) reward += options_.reward_defeat;
    if (options_.reward_sparse) reward = code == 1 ? 1.0 : code == -1 ? -1.0 : 0.0;
  } else if (t_ >= episode_limit_) {
    (options_.continuing_episode ? r.truncated : r.terminated) = true;
    if (options_.reward_sparse) reward = 0;
  } else if (options_.reward_sparse) {
    reward = 0;
  }
  if (options_.reward_scale && !options_.reward_sparse)
    reward /= max_reward_ / options_.reward_scale_rate;
  r.reward = static_cast<float>(reward);
  ended_ = r.terminated || r.truncated;
  return r;
}

void Smacsim::write_agent_obs(int agent, float* out) const {
  std::fill(out, out + spec_.obs_dim, 0.0f);
  const Unit& u = units_[static_cast<size_t>(agent)];
  if (!u.alive) return;
  const uint8_t* avail = avail_.data() + static_cast<size_t>(agent * n_actions_);
  const int bits = map_->unit_type_bits;
  float* p = out;
  for (int d = kNorth; d <= kWest; ++d) *p++ = avail[d];
  for (int j = 0; j < n_enemies_; ++j, p += enemy_feats_) {
    const Unit& e = units_[static_cast<size_t>(n_agents_ + j)];
    float dx = e.x - u.x, dy = e.y - u.y;
    float dist = std::sqrt(dx * dx + dy * dy);
    if (!e.alive || dist >= kSightRange) continue;
    p[0] = avail[kActionsNoAttack + j];  // for a medivac: heal ally j (as in SMAC)
    p[1] = dist / kSightRange;
    p[2] = dx / kSightRange;
    p[3] = dy / kSightRange;
    int k = 4;
    if (options_.obs_all_health) {
      p[k++] = e.health / e.stats->health;
      if (enemy_shields_) p[k++] = e.stats->shield > 0 ? e.shield / e.stats->shield : 0.0f;
    }
    if (bits > 0 && e.type_index >= 0) p[k + e.type_index] = 1.0f;
  }
  for (int a = 0, row = 0; a < n_agents_; ++a) {
    if (a == agent) continue;
    float* q = p + row++ * ally_feats_;
    const Unit& v = units_[static_cast<size_t>(a)];
    float dx = v.x - u.x, dy = v.y - u.y;
    float dist = std::sqrt(dx * dx + dy * dy);
    if (!v.alive || dist >= kSightRange) continue;
    q[0] = 1.0f;
    q[1] = dist / kSightRange;
    q[2] = dx / kSightRange;
    q[3] = dy / kSightRange;
    int k = 4;
    if (options_.obs_all_health) {
      q[k++] = v.health / v.stats->health;
      if (ally_shields_) q[k++] = v.stats->shield > 0 ? v.shield / v.stats->shield : 0.0f;
    }
    if (bits > 0 && v.type_index >= 0) q[k + v.type_index] = 1.0f;
    k += bits;
    const int64_t last = last_actions_[static_cast<size_t>(a)];
    if (options_.obs_last_action && last >= 0) q[k + last] = 1.0f;
  }
  p += (n_agents_ - 1) * ally_feats_;
  if (options_.obs_own_health) {
    *p++ = u.health / u.stats->health;
    if (ally_shields_) *p++ = u.stats->shield > 0 ? u.shield / u.stats->shield : 0.0f;
  }
  if (bits > 0 && u.type_index >= 0) p[u.type_index] = 1.0f;
  p += bits;
  if (options_.obs_timestep_number)
    *p++ = static_cast<float>(t_) / static_cast<float>(episode_limit_);
}

void Smacsim::write_obs(float* out) const {
  update_avail();
  for (int i = 0; i < n_agents_; ++i)
    write_agent_obs(i, out + static_cast<size_t>(i * spec_.obs_dim));
}

void Smacsim::write_state(float* out) const {
  if (options_.obs_instead_of_state) {
    write_obs(out);
    return;
  }
  std::fill(out, out + spec_.state_dim, 0.0f);
  const int bits = map_->unit_type_bits;
  const float centre = kMapSize / 2.0f, extent = static_cast<float>(kMapSize);
  float* p = out;
  const int ally_width = 4 + (ally_shields_ ? 1 : 0) + bits;
  for (int i = 0; i < n_agents_; ++i, p += ally_width) {
    const Unit& u = units_[static_cast<size_t>(i)];
    if (!u.alive) continue;
    p[0] = u.health / u.stats->health;
    p[1] = u.stats->heals ? u.energy / u.stats->max_cooldown_loops
                          : u.cooldown / u.stats->max_cooldown_loops;
    p[2] = (u.x - centre) / extent;
    p[3] = (u.y - centre) / extent;
    int k = 4;
    if (ally_shields_) p[k++] = u.stats->shield > 0 ? u.shield / u.stats->shield : 0.0f;
    if (bits > 0 && u.type_index >= 0) p[k + u.type_index] = 1.0f;
  }
  const int enemy_width = 3 + (enemy_shields_ ? 1 : 0) + bits;
  for (int j = 0; j < n_enemies_; ++j, p += enemy_width) {
    const Unit& e = units_[static_cast<size_t>(n_agents_ + j)];
    if (!e.alive) continue;
    p[0] = e.health / e.stats->health;
    p[1] = (e.x - centre) / extent;
    p[2] = (e.y - centre) / extent;
    int k = 3;
    if (enemy_shields_) p[k++] = e.stats->shield > 0 ? e.shield / e.stats->shield : 0.0f;
    if (bits > 0 && e.type_index >= 0) p[k + e.type_index] = 1.0f;
  }
  if (options_.state_last_action) {
    for (int i = 0; i < n_agents_; ++i, p += n_actions_)
      if (last_actions_[static_cast<size_t>(i)] >= 0)
        p[last_actions_[static_cast<size_t>(i)]] = 1.0f;
  }
  if (options_.state_timestep_number)
    *p = static_cast<float>(t_) / static_cast<float>(episode_limit_);
}

int Smacsim::dead_allies() const {
  int n = 0;
  for (int i = 0; i < n_agents_; ++i) n += units_[static_cast<size_t>(i)].alive ? 0 : 1;
  return n;
}

int Smacsim::dead_enemies() const {
  int n = 0;
  for (int i = n_agents_; i < static_cast<int>(units_.size()); ++i)
    n += units_[static_cast<size_t>(i)].alive ? 0 : 1;
  return n;
}

}  // namespace utopia::envs::smacsim
