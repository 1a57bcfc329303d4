// SC2 unit statistics for smacsim, in one time base: game seconds (16 game loops per
// game second; SMAC's agent step is 8 loops = 0.5 game s). Speeds are per game second;
// weapon cooldowns are Liquipedia's "Faster" values x 1.4, converted to game loops.
// Sources per value are noted in unit_stats.cpp.
#pragma once

#include <cstdint>
#include <string>

namespace utopia::envs::smacsim {

enum class UnitType : uint8_t {
  kMarine,
  kMarauder,
  kMedivac,
  kStalker,
  kZealot,
  kColossus,
  kHydralisk,
  kZergling,
  kBaneling,
  kSpineCrawler,
  kCount
};

enum Attribute : uint8_t {
  kLight = 1,
  kArmored = 2,
  kBiological = 4,
  kMechanical = 8,
  kMassive = 16,
  kStructure = 32,
};

enum class Race : uint8_t { kTerran, kProtoss, kZerg };

struct UnitStats {
  const char* name;
  Race race;
  float health;
  float shield;  // Protoss only; regenerates 2/s after 10 s without damage
  float armor;
  float damage;        // per attack
  float bonus_damage;  // added against `bonus_against`
  uint8_t bonus_against;
  int attacks;           // hits per volley (zealot 2, colossus 2)
  float cooldown_loops;  // game loops between volleys (0 for units without a weapon)
  float range;           // weapon (or heal) range, edge to edge
  float speed;           // distance per game second
  float radius;
  float sight;
  uint8_t attributes;
  float hp_regen;            // per game second (zerg)
  float max_cooldown_loops;  // SMAC's normalisation of the cooldown in the state
  bool is_air;
  bool heals;           // medivac
  bool suicide;         // baneling: explodes on attack, area damage
  float splash_radius;  // baneling area; colossus: half-length of the line splash
};

const UnitStats& stats_of(UnitType type);
UnitType unit_type_from_name(const std::string& name);  // throws std::out_of_range

// SC2 time base.
constexpr int kLoopsPerSecond = 16;
constexpr int kLoopsPerStep = 8;  // SMAC step_mul
constexpr float kLoopSeconds = 1.0f / kLoopsPerSecond;

// Medivac (SC2 LotV, converted to game seconds): 9 hp healed per game second at 1
// energy per 3 hp; energy regenerates 0.5625 per game second, max 200, starts at 50.
constexpr float kHealPerSecond = 9.0f;
constexpr float kHealthPerEnergy = 3.0f;
constexpr float kEnergyRegenPerSecond = 0.5625f;
constexpr float kMaxEnergy = 200.0f;
constexpr float kStartEnergy = 50.0f;
// Protoss shields regenerate 2 per game second after 10 game seconds without damage.
constexpr float kShieldRegenPerSecond = 2.0f;
constexpr float kShieldRegenDelaySeconds = 10.0f;

}  // namespace utopia::envs::smacsim
