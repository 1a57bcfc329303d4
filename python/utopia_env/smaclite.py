"""SMAClite (pure-Python SMAC) behind the bridge: gymnasium.make("smaclite/<map>-v0").

Needs `pip install smaclite` (and gymnasium). SMAClite follows SMAC's interface
(get_obs, get_state, get_avail_actions on the unwrapped env); episodes are cut at
`episode_limit` steps, SMAC's limit for the map unless given.
"""

# SMAC's episode limits of the maps SMAClite ships (used when the env has none).
SMAC_LIMITS = {"2s3z": 120, "3s5z": 150, "3s5z_vs_3s6z": 170, "5m_vs_6m": 70, "10m_vs_11m": 150,
               "27m_vs_30m": 180, "3s_vs_5z": 250, "2c_vs_64zg": 400, "corridor": 400,
               "MMM": 150, "MMM2": 180, "bane_vs_bane": 200, "2s_vs_1sc": 300, "3m": 60,
               "8m": 120, "25m": 150, "6h_vs_8z": 150, "8m_vs_9m": 120, "1c3s5z": 180}


# The maps SMAClite registers (smaclite/<name>-v0), from its source.
SMACLITE_MAPS = ("2s3z", "3s5z", "MMM", "MMM2", "10m_vs_11m", "27m_vs_30m", "3s_vs_5z",
                 "2s_vs_1sc", "bane_vs_bane", "2c_vs_64zg", "corridor", "3s5z_vs_3s6z")


class Smaclite:
    def __init__(self, map_name, episode_limit=None, **kwargs):
        if map_name not in SMACLITE_MAPS:
            raise ValueError("SMAClite has no map %r; its maps are %s"
                             % (map_name, ", ".join(SMACLITE_MAPS)))
        import gymnasium  # imported lazily: the core needs neither
        import smaclite  # noqa: F401  (registers the smaclite/ envs)

        self.map_name = map_name
        self.env = gymnasium.make("smaclite/%s-v0" % map_name, **kwargs)
        self.raw = self.env.unwrapped
        self.n_agents = int(self.raw.n_agents)
        limit = episode_limit or getattr(self.raw, "episode_limit", None)
        self.episode_limit = int(limit or SMAC_LIMITS.get(map_name, 200))
        self.t = 0

    def spec(self):
        obs, _ = self.env.reset(seed=0)
        return {"name": "smaclite_" + self.map_name, "n_agents": self.n_agents,
                "obs_dim": len(obs[0]), "state_dim": len(self.raw.get_state()),
                "n_actions": len(self.raw.get_avail_actions()[0]),
                "episode_limit": self.episode_limit, "reports_win": True}

    def _observe(self, obs):
        return obs, self.raw.get_state(), self.raw.get_avail_actions()

    def reset(self, seed):
        self.t = 0
        obs, _ = self.env.reset(seed=int(seed) % (2 ** 31))
        return self._observe(obs)

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        self.t += 1
        truncated = (bool(truncated) or self.t >= self.episode_limit) and not terminated
        won = bool(info.get("battle_won", False))
        return (*self._observe(obs), reward, terminated, truncated, {"won": won})

    def close(self):
        self.env.close()
