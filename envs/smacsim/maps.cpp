#include "envs/smacsim/maps.h"

#include <stdexcept>

namespace utopia::envs::smacsim {

namespace {

using U = UnitType;

// The standard strip of the marine, stalker/zealot and MMM maps.
const std::vector<CellRect> kStrip = {{8, 24, 0, 32}};
const std::vector<CellRect> kOpen = {{0, 32, 0, 32}};
const std::vector<CellRect> kCorridor = {{2, 12, 2, 12},   {12, 14, 12, 14}, {14, 16, 14, 26},
                                         {16, 18, 14, 28}, {18, 22, 12, 30}, {22, 24, 14, 30},
                                         {24, 26, 16, 30}, {26, 28, 18, 30}, {28, 30, 20, 30}};
const std::vector<CellRect> kSoManyBaneling = {
    {2, 4, 2, 8},     {4, 8, 2, 12},    {8, 12, 4, 16},   {12, 16, 8, 20}, {16, 18, 10, 20},
    {18, 22, 14, 26}, {22, 24, 16, 30}, {24, 28, 20, 30}, {28, 30, 22, 30}};
const std::vector<CellRect> kRavine = {{6, 8, 4, 28},   {8, 10, 2, 30},   {10, 12, 0, 32},
                                       {12, 14, 0, 4},  {12, 14, 28, 32}, {14, 16, 0, 32},
                                       {16, 18, 2, 30}, {18, 20, 8, 24}};
const std::vector<CellRect> kOctagon = {
    {6, 8, 10, 22}, {8, 10, 8, 24}, {10, 22, 6, 26}, {22, 24, 8, 24}, {24, 26, 10, 22}};
const std::vector<CellRect> kArena6h = {{8, 10, 10, 20}, {10, 18, 8, 22}, {18, 20, 10, 20}};
const std::vector<CellRect> kArena2s = {{8, 20, 8, 20}, {20, 22, 10, 18}, {22, 24, 12, 16}};

MapInfo special(std::string name, std::vector<SpawnGroup> allies, std::vector<SpawnGroup> enemies,
                int limit, Race ally_race, Race enemy_race, int bits, std::string map_type,
                std::vector<CellRect> pathable, EnemyOrder order, float ax, float ay) {
  MapInfo m;
  m.name = std::move(name);
  m.allies = std::move(allies);
  m.enemies = std::move(enemies);
  m.episode_limit = limit;
  m.ally_race = ally_race;
  m.enemy_race = enemy_race;
  m.unit_type_bits = bits;
  m.map_type = std::move(map_type);
  m.pathable = std::move(pathable);
  m.enemy_order = order;
  m.attack_x = ax;
  m.attack_y = ay;
  return m;
}

// The standard strip: enemies attack-move to the allies' spawn point (9, 16).
MapInfo strip_map(std::string name, std::vector<SpawnGroup> allies, std::vector<SpawnGroup> enemies,
                  int limit, Race race, int bits, std::string map_type) {
  return special(std::move(name), std::move(allies), std::move(enemies), limit, race, race, bits,
                 std::move(map_type), kStrip, EnemyOrder::kAttackMove, 9, 16);
}

std::vector<SpawnGroup> at_ally_point(std::vector<std::pair<UnitType, int>> roster) {
  std::vector<SpawnGroup> out;
  for (auto [type, n] : roster) out.push_back({type, n, 9, 16});
  return out;
}

std::vector<SpawnGroup> at_enemy_point(std::vector<std::pair<UnitType, int>> roster) {
  std::vector<SpawnGroup> out;
  for (auto [type, n] : roster) out.push_back({type, n, 23, 16});
  return out;
}

MapInfo marines(const std::string& name, int allies, int enemies, int limit) {
  return strip_map(name, at_ally_point({{U::kMarine, allies}}),
                   at_enemy_point({{U::kMarine, enemies}}), limit, Race::kTerran, 0, "marines");
}

MapInfo stalkers_zealots(const std::string& name, int s, int z, int es, int ez, int limit) {
  return strip_map(name, at_ally_point({{U::kStalker, s}, {U::kZealot, z}}),
                   at_enemy_point({{U::kStalker, es}, {U::kZealot, ez}}), limit, Race::kProtoss, 2,
                   "stalkers_and_zealots");
}

MapInfo mmm(const std::string& name, int marauders, int marines_, int e_marauders, int e_marines,
            int limit) {
  return strip_map(
      name, at_ally_point({{U::kMedivac, 1}, {U::kMarauder, marauders}, {U::kMarine, marines_}}),
      at_enemy_point({{U::kMedivac, 1}, {U::kMarauder, e_marauders}, {U::kMarine, e_marines}}),
      limit, Race::kTerran, 3, "MMM");
}

std::vector<MapInfo> build_maps() {
  std::vector<MapInfo> maps = {
      marines("3m", 3, 3, 60),
      marines("8m", 8, 8, 120),
      marines("25m", 25, 25, 150),
      marines("5m_vs_6m", 5, 6, 70),
      marines("8m_vs_9m", 8, 9, 120),
      marines("10m_vs_11m", 10, 11, 150),
      marines("27m_vs_30m", 27, 30, 180),
      stalkers_zealots("2s3z", 2, 3, 2, 3, 120),
      stalkers_zealots("3s5z", 3, 5, 3, 5, 150),
      stalkers_zealots("3s5z_vs_3s6z", 3, 5, 3, 6, 170),
      strip_map("1c3s5z", at_ally_point({{U::kColossus, 1}, {U::kStalker, 3}, {U::kZealot, 5}}),
                at_enemy_point({{U::kColossus, 1}, {U::kStalker, 3}, {U::kZealot, 5}}), 180,
                Race::kProtoss, 3, "colossi_stalkers_zealots"),
      mmm("MMM", 2, 7, 2, 7, 150),
      mmm("MMM2", 2, 7, 3, 8, 180),
      special("3s_vs_5z", at_ally_point({{U::kStalker, 3}}), at_enemy_point({{U::kZealot, 5}}), 250,
              Race::kProtoss, Race::kProtoss, 0, "stalkers", kOpen, EnemyOrder::kAttackMove, 9, 16),
      special("2s_vs_1sc", {{U::kStalker, 1, 11.12f, 10.34f}, {U::kStalker, 1, 16.98f, 10.37f}},
              {{U::kSpineCrawler, 1, 13.92f, 20.04f}}, 300, Race::kProtoss, Race::kZerg, 0,
              "stalkers", kArena2s, EnemyOrder::kHold, 13.92f, 20.04f),
      special("2c_vs_64zg", {{U::kColossus, 2, 16, 16}}, {{U::kZergling, 64, 16, 9}}, 400,
              Race::kProtoss, Race::kZerg, 0, "colossus", kRavine, EnemyOrder::kAttackAlliedGroup,
              16, 16),
      special("corridor", {{U::kZealot, 6, 19.04f, 19.12f}}, {{U::kZergling, 24, 27.91f, 28.24f}},
              400, Race::kProtoss, Race::kZerg, 0, "zealots", kCorridor, EnemyOrder::kAttackMove,
              4.47f, 4.33f),
      special("6h_vs_8z", {{U::kHydralisk, 6, 14.60f, 9.49f}}, {{U::kZealot, 8, 14.41f, 16.76f}},
              150, Race::kZerg, Race::kProtoss, 0, "hydralisks", kArena6h, EnemyOrder::kAttackMove,
              14.60f, 9.49f),
      special("bane_vs_bane", {{U::kBaneling, 4, 16, 8}, {U::kZergling, 20, 16, 11}},
              {{U::kBaneling, 4, 16, 24}, {U::kZergling, 20, 16, 21}}, 200, Race::kZerg,
              Race::kZerg, 2, "bane", kOctagon, EnemyOrder::kAttackMove, 16, 8),
      special("so_many_baneling", {{U::kZealot, 7, 11.47f, 12.02f}},
              {{U::kBaneling, 32, 27.91f, 28.24f}}, 100, Race::kProtoss, Race::kZerg, 0, "zealots",
              kSoManyBaneling, EnemyOrder::kAttackMove, 4.47f, 4.33f),
  };
  return maps;
}

}  // namespace

int MapInfo::n_agents() const {
  int n = 0;
  for (const auto& g : allies) n += g.count;
  return n;
}

int MapInfo::n_enemies() const {
  int n = 0;
  for (const auto& g : enemies) n += g.count;
  return n;
}

const std::vector<MapInfo>& all_maps() {
  static const std::vector<MapInfo> maps = build_maps();
  return maps;
}

const MapInfo& map_by_name(const std::string& name) {
  for (const auto& m : all_maps())
    if (m.name == name) return m;
  throw std::out_of_range("unknown smacsim map " + name);
}

std::vector<std::string> map_names() {
  std::vector<std::string> names;
  for (const auto& m : all_maps()) names.push_back(m.name);
  return names;
}

int unit_type_index(const std::string& map_type, UnitType type, bool ally) {
  if (map_type == "stalkers_and_zealots") {
    if (ally) return type == U::kStalker ? 0 : 1;
    return type == U::kZealot ? 0 : 1;
  }
  if (map_type == "colossi_stalkers_zealots")
    return type == U::kColossus ? 0 : type == U::kStalker ? 1 : 2;
  if (map_type == "MMM") return type == U::kMarauder ? 0 : type == U::kMarine ? 1 : 2;
  if (map_type == "bane") return type == U::kBaneling ? 0 : 1;
  return -1;
}

std::array<bool, kMapSize * kMapSize> pathing_grid(const MapInfo& map) {
  std::array<bool, kMapSize * kMapSize> grid{};
  for (const auto& r : map.pathable)
    for (int y = r.y_lo; y < r.y_hi; ++y)
      for (int x = r.x_lo; x < r.x_hi; ++x) grid[static_cast<size_t>(x * kMapSize + y)] = true;
  return grid;
}

}  // namespace utopia::envs::smacsim
