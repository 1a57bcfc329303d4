"""A PettingZoo parallel environment behind the bridge.

`module` names a module with a `parallel_env(**kwargs)` factory (for example
pettingzoo.mpe.simple_spread_v3), or pass an env object to ParallelEnvAdapter directly.
Agents keep the order of `possible_agents`. Observations are flattened and zero-padded
to the largest agent's size; an observation that is a dict with "observation" and
"action_mask" (PettingZoo's convention), or an "action_mask" in the agent's info, gives
the available actions. An agent that has left the episode observes zeros and may only
take action 0. The team reward is the mean (or sum) of the agents' rewards. The state
is env.state() where the env has one, else all observations side by side.
"""

import importlib

from .protocol import flatten


def _flat(x):
    return [float(v) for v in flatten(x)]


class ParallelEnvAdapter:
    def __init__(self, env, episode_limit, team_reward="mean", name="pettingzoo"):
        if team_reward not in ("mean", "sum"):
            raise ValueError("team_reward must be mean or sum")
        self.env = env
        self.name = name
        self.agents = list(env.possible_agents)
        self.episode_limit = int(episode_limit)
        self.team_reward = team_reward
        self.n_actions = max(int(env.action_space(a).n) for a in self.agents)
        self.obs_dim = max(len(self._split(env.observation_space(a).sample(), {})[0])
                           for a in self.agents)
        self.has_state = True
        obs, _ = self._reset(0)
        self.state_dim = len(self._state(obs))
        self.t = 0

    def _reset(self, seed):
        out = self.env.reset(seed=seed)
        return out if isinstance(out, tuple) else (out, {})

    @staticmethod
    def _split(observation, info):
        mask = info.get("action_mask") if isinstance(info, dict) else None
        if isinstance(observation, dict) and "observation" in observation:
            mask = observation.get("action_mask", mask)
            observation = observation["observation"]
        return _flat(observation), mask

    def _rows(self, obs, infos, live=None):
        """Per-agent rows; an agent not in `live` (default: those observed) is gone."""
        live = set(obs) if live is None else live
        rows = [[0.0] * self.obs_dim for _ in self.agents]
        avail = [[0] * self.n_actions for _ in self.agents]
        for i, agent in enumerate(self.agents):
            if agent not in live or agent not in obs:
                avail[i][0] = 1  # gone: a no-op
                continue
            flat, mask = self._split(obs[agent], infos.get(agent, {}))
            rows[i][:len(flat)] = flat
            own = int(self.env.action_space(agent).n)
            mask = [1] * own if mask is None else [1 if m else 0 for m in flatten(mask)[:own]]
            avail[i][:own] = mask
        return rows, avail

    def _state(self, obs):
        if self.has_state:
            try:
                return _flat(self.env.state())
            except (NotImplementedError, AttributeError):
                self.has_state = False
        return [v for row in self._rows(obs, {})[0] for v in row]

    def spec(self):
        return {"name": self.name, "n_agents": len(self.agents), "obs_dim": int(self.obs_dim),
                "state_dim": int(self.state_dim), "n_actions": self.n_actions,
                "episode_limit": self.episode_limit}

    def reset(self, seed):
        self.t = 0
        obs, infos = self._reset(int(seed) % (2 ** 31))
        rows, avail = self._rows(obs, infos)
        return rows, self._state(obs), avail

    def step(self, actions):
        live = set(self.env.agents)
        obs, rewards, terms, truncs, infos = self.env.step(
            {a: int(actions[i]) for i, a in enumerate(self.agents) if a in live})
        self.t += 1
        values = [float(rewards.get(a, 0.0)) for a in self.agents]
        reward = sum(values) / (len(values) if self.team_reward == "mean" else 1)
        ended = [a for a in live if terms.get(a, False) or truncs.get(a, False)]
        terminated = all(terms.get(a, False) for a in live) or (
            not self.env.agents and not any(truncs.values()))
        truncated = not terminated and (len(ended) == len(live) or self.t >= self.episode_limit)
        rows, avail = self._rows(obs, infos, set(self.env.agents))
        return rows, self._state(obs), avail, reward, terminated, truncated, {}

    def close(self):
        self.env.close()


def make(module, episode_limit, team_reward="mean", **kwargs):
    env = importlib.import_module(module).parallel_env(**kwargs)
    return ParallelEnvAdapter(env, episode_limit, team_reward, name=module.rsplit(".", 1)[-1])
