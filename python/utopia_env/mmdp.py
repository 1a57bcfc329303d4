"""A pure-Python port of utopia's mmdp (envs/mmdp/mmdp.cpp), for the bridge's tests:
through the bridge it must give exactly the episodes of the in-process env."""

NODES = ["I", "S1", "B", "S2", "G"]
INIT, SIDE1, REBOUND, SIDE2, GOAL = range(5)
STAY, FORWARD, BACK = range(3)


import time


class Mmdp:
    def __init__(self, goal_reward=20, episode_limit=20, step_delay_ms=0.0, nan_after_steps=0):
        if goal_reward not in (1, 20):
            raise ValueError("goal_reward must be 1 or 20")
        self.goal_reward = float(goal_reward)
        self.episode_limit = int(episode_limit)
        self.step_delay = float(step_delay_ms) / 1000.0  # to measure the bridge's concurrency
        # > 0: a NaN in agent 0's first observation feature after this many steps in all
        # (a faulty simulator, for the framework's tests).
        self.nan_after_steps = int(nan_after_steps)
        self.steps_taken = 0
        self.nodes = [INIT, INIT]
        self.t = 0

    def spec(self):
        obs_features = ["%s_at_%s" % (who, n) for who in ("own", "mate") for n in NODES]
        state_features = ["agent%d_at_%s" % (i, n) for i in range(2) for n in NODES]
        return {"name": "mmdp", "n_agents": 2, "obs_dim": 11, "state_dim": 11,
                "n_actions": 3, "episode_limit": self.episode_limit,
                "obs_features": obs_features + ["time"],
                "state_features": state_features + ["time"],
                "reports_end_step": True, "optimal_end_step": 5}

    def _time(self):
        return self.t / self.episode_limit

    def _observe(self):
        obs = []
        for i in range(2):
            row = [0.0] * 11
            row[self.nodes[i]] = 1.0
            row[5 + self.nodes[1 - i]] = 1.0
            row[10] = self._time()
            obs.append(row)
        state = [0.0] * 11
        state[self.nodes[0]] = 1.0
        state[5 + self.nodes[1]] = 1.0
        state[10] = self._time()
        return obs, state, [[1, 1, 1], [1, 1, 1]]

    def reset(self, seed):  # the task is deterministic
        self.nodes = [INIT, INIT]
        self.t = 0
        return self._observe()

    def step(self, actions):
        if len(actions) != 2 or any(a not in (STAY, FORWARD, BACK) for a in actions):
            raise ValueError("mmdp takes two actions in {0, 1, 2}, got %r" % (actions,))
        if self.step_delay > 0:
            time.sleep(self.step_delay)  # a stand-in for a slow simulator (StarCraft II)
        for i in range(2):
            if self.nodes[i] == GOAL:
                continue
            if actions[i] == FORWARD:
                self.nodes[i] += 1
            elif actions[i] == BACK:
                self.nodes[i] = max(0, self.nodes[i] - 1)
        if self.nodes == [REBOUND, REBOUND]:
            self.nodes = [INIT, INIT]
        self.t += 1
        both = self.nodes == [GOAL, GOAL]
        reward = self.goal_reward if both else -1.0
        truncated = not both and self.t >= self.episode_limit
        obs, state, avail = self._observe()
        self.steps_taken += 1
        if 0 < self.nan_after_steps <= self.steps_taken:
            obs[0][0] = float("nan")
        return obs, state, avail, reward, both, truncated, {"won": both}

    def close(self):
        pass
