"""The real SMAC (StarCraft II) behind the bridge: smac.env.StarCraft2Env.

Needs StarCraft II and `pip install git+https://github.com/oxwhirl/smac.git`. SMAC
seeds the game once, when the env is built: the first reset's seed is used for that;
later episodes follow from it (StarCraft II is not reproducible per episode anyway).
SMAC reports the episode limit as a termination with info["episode_limit"]; here it is
a truncation, as utopia's envs report it.
"""


class Smac:
    def __init__(self, map_name, **kwargs):
        self.map_name = map_name
        self.kwargs = kwargs
        self.env = None
        self.info = None
        self._build(kwargs.get("seed"))

    def _build(self, seed):
        from smac.env import StarCraft2Env  # imported lazily: the core needs no SMAC

        kwargs = dict(self.kwargs)
        if seed is not None:
            kwargs["seed"] = int(seed) % (2 ** 31)
        self.env = StarCraft2Env(map_name=self.map_name, **kwargs)
        self.info = self.env.get_env_info()
        self.seeded = seed is not None

    def spec(self):
        info = self.info
        spec = {"name": "smac_" + self.map_name, "n_agents": info["n_agents"],
                "obs_dim": info["obs_shape"], "state_dim": info["state_shape"],
                "n_actions": info["n_actions"], "episode_limit": info["episode_limit"],
                "reports_win": True}
        for key, method in (("obs_features", "get_obs_feature_names"),
                            ("state_features", "get_state_feature_names")):
            if hasattr(self.env, method):
                names = list(getattr(self.env, method)())
                if len(names) == spec["obs_dim" if key == "obs_features" else "state_dim"]:
                    spec[key] = names
        return spec

    def _observe(self):
        return self.env.get_obs(), self.env.get_state(), self.env.get_avail_actions()

    def reset(self, seed):
        if not self.seeded:
            self.env.close()
            self._build(seed)
        self.env.reset()
        return self._observe()

    def step(self, actions):
        reward, terminated, info = self.env.step(actions)
        truncated = bool(info.get("episode_limit", False))
        info = {"won": bool(info.get("battle_won", False)),
                "dead_allies": info.get("dead_allies"), "dead_enemies": info.get("dead_enemies")}
        obs, state, avail = self._observe()
        return obs, state, avail, reward, terminated and not truncated, truncated, info

    def close(self):
        if self.env is not None:
            self.env.close()
