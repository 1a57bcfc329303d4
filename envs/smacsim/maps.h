// SMAC's maps under SMAC's names: rosters, spawn points, episode limits, races, unit
// type bits and map types (smac_maps.py), pathable cells and the enemy's orders
// (decoded from the .SC2Map files; smac-facts.md section 6).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "envs/smacsim/unit_stats.h"

namespace utopia::envs::smacsim {

constexpr int kMapSize = 32;  // every SMAC map is 32 x 32, playable 0..32

struct SpawnGroup {
  UnitType type;
  int count;
  float x, y;
};

// Pathable cells: rows of [y_lo, y_hi) x [x_lo, x_hi) rectangles.
struct CellRect {
  int y_lo, y_hi, x_lo, x_hi;
};

enum class EnemyOrder {
  kAttackMove,         // one attack-move toward (attack_x, attack_y)
  kAttackAlliedGroup,  // attack the allied units directly (2c_vs_64zg)
  kHold,               // no order: a static defence (2s_vs_1sc)
};

struct MapInfo {
  std::string name;
  std::vector<SpawnGroup> allies;
  std::vector<SpawnGroup> enemies;
  int episode_limit;
  Race ally_race;
  Race enemy_race;
  int unit_type_bits;
  std::string map_type;
  std::vector<CellRect> pathable;
  EnemyOrder enemy_order;
  float attack_x = 0, attack_y = 0;

  int n_agents() const;
  int n_enemies() const;
};

const std::vector<MapInfo>& all_maps();
// Throws std::out_of_range for an unknown name.
const MapInfo& map_by_name(const std::string& name);
std::vector<std::string> map_names();

// The unit-type one-hot index of a unit on a map type (SMAC's get_unit_type_id),
// or -1 when the map has no type bits. Enemies on stalkers_and_zealots maps use
// zealot = 0, stalker = 1 (smac issue #33).
int unit_type_index(const std::string& map_type, UnitType type, bool ally);

// 32 x 32 pathing grid, index [x * 32 + y].
std::array<bool, kMapSize * kMapSize> pathing_grid(const MapInfo& map);

}  // namespace utopia::envs::smacsim
