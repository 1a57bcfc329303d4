#include "envs/smacsim/unit_stats.h"

#include <stdexcept>

namespace utopia::envs::smacsim {

namespace {

// Cooldown in game loops from Liquipedia's "Faster" seconds: x 1.4 (game s) x 16.
constexpr float faster_cooldown_loops(float faster_seconds) { return faster_seconds * 1.4f * 16.0f; }

// Sources: health, shield, armor, speed, radius and sight are the SMAC map data
// ("_RL" unit copies in the .SC2Map files, smac-facts.md section 5, column SC2-map);
// weapons (damage, bonus, attacks, cooldown, range) are SC2 LotV values from
// Liquipedia (as in SMAClite's JSON); max_cooldown_loops is SMAC's
// unit_max_cooldown table (starcraft2.py); medivac energy and heal as in unit_stats.h.
// Zealot radius 0.5 is base SC2 (not overridden in the map data; unconfirmed).
// Spine crawler (enemy only, absent from the map data): SMAClite's values.
// Baneling: 16 (+19 vs light), area radius 2.2 (SC2 LotV; SMAClite uses 80 flat).
const UnitStats kStats[] = {
    // name, race, hp, shield, armor, dmg, bonus, vs, attacks, cooldown, range, speed, radius,
    // sight, attributes, regen, max_cd, air, heals, suicide, splash
    {"marine", Race::kTerran, 45, 0, 0, 6, 0, 0, 1, faster_cooldown_loops(0.61f), 5, 2.25f, 0.375f,
     9, kLight | kBiological, 0, 15, false, false, false, 0},
    {"marauder", Race::kTerran, 125, 0, 1, 10, 10, kArmored, 1, faster_cooldown_loops(1.07f), 6,
     2.25f, 0.5625f, 10, kArmored | kBiological, 0, 25, false, false, false, 0},
    {"medivac", Race::kTerran, 150, 0, 1, 0, 0, 0, 0, 0, 4, 2.75f, 0.75f, 11,
     kArmored | kMechanical, 0, 200, true, true, false, 0},
    {"stalker", Race::kProtoss, 80, 80, 1, 13, 5, kArmored, 1, faster_cooldown_loops(1.34f), 6,
     2.9531f, 0.625f, 10, kArmored | kMechanical, 0, 35, false, false, false, 0},
    {"zealot", Race::kProtoss, 100, 50, 1, 8, 0, 0, 2, faster_cooldown_loops(0.86f), 0.1f, 2.25f,
     0.5f, 9, kLight | kBiological, 0, 22, false, false, false, 0},
    {"colossus", Race::kProtoss, 200, 150, 1, 10, 5, kLight, 2, faster_cooldown_loops(1.07f), 7,
     2.25f, 1.0f, 10, kArmored | kMechanical | kMassive, 0, 24, false, false, false, 1.4f},
    {"hydralisk", Race::kZerg, 80, 0, 0, 12, 0, 0, 1, faster_cooldown_loops(0.59f), 5, 2.25f,
     0.625f, 9, kLight | kBiological, 0.2734f, 10, false, false, false, 0},
    {"zergling", Race::kZerg, 35, 0, 0, 5, 0, 0, 1, faster_cooldown_loops(0.497f), 0.1f, 2.9531f,
     0.375f, 8, kLight | kBiological, 0.2734f, 11, false, false, false, 0},
    {"baneling", Race::kZerg, 30, 0, 0, 16, 19, kLight, 1, 1, 0.25f, 2.5f, 0.375f, 8, kBiological,
     0.2734f, 1, false, false, true, 2.2f},
    {"spine_crawler", Race::kZerg, 300, 0, 2, 25, 5, kArmored, 1, faster_cooldown_loops(1.32f), 7,
     0, 0.5f, 10, kArmored | kBiological | kStructure, 0.2734f, 15, false, false, false, 0},
};

static_assert(sizeof(kStats) / sizeof(kStats[0]) == static_cast<size_t>(UnitType::kCount));

}  // namespace

const UnitStats& stats_of(UnitType type) { return kStats[static_cast<size_t>(type)]; }

UnitType unit_type_from_name(const std::string& name) {
  for (size_t i = 0; i < static_cast<size_t>(UnitType::kCount); ++i)
    if (name == kStats[i].name) return static_cast<UnitType>(i);
  throw std::out_of_range("unknown unit type " + name);
}

}  // namespace utopia::envs::smacsim
