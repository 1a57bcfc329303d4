"""The Python side of the external-env bridge: the protocol loop, the mmdp port, and
the SMAC, SMAClite and PettingZoo adapters against stand-ins that follow those
packages' interfaces (the packages themselves are not installed here)."""

import base64
import io
import json
import os
import struct
import sys
import types
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))

from utopia_env import PROTOCOL_VERSION  # noqa: E402
from utopia_env.mmdp import Mmdp  # noqa: E402
from utopia_env.protocol import encode_flags, encode_floats  # noqa: E402
from utopia_env.server import serve  # noqa: E402


def floats(text):
    data = base64.b64decode(text)
    return list(struct.unpack("<%df" % (len(data) // 4), data))


def converse(make_adapter, *requests):
    out = io.StringIO()
    serve(make_adapter, io.StringIO("".join(json.dumps(r) + "\n" for r in requests)), out)
    return [json.loads(line) for line in out.getvalue().splitlines()]


class ProtocolTest(unittest.TestCase):
    def test_arrays_are_little_endian_float32_and_bytes(self):
        self.assertEqual(base64.b64decode(encode_floats([[1.0], [-2.5]])),
                         b"\x00\x00\x80\x3f\x00\x00\x20\xc0")
        self.assertEqual(base64.b64decode(encode_flags([[1, 0], [True, False]])), b"\x01\x00\x01\x00")

    def test_a_conversation_with_the_mmdp_server(self):
        replies = converse(Mmdp, {"type": "hello", "protocol": PROTOCOL_VERSION},
                           {"type": "reset", "seed": 4}, {"type": "step", "actions": [1, 1]},
                           {"type": "close"})
        self.assertEqual([r["type"] for r in replies], ["spec", "reset", "step", "bye"])
        self.assertEqual(replies[0]["spec"]["obs_dim"], 11)
        obs = floats(replies[2]["obs"])
        self.assertEqual(obs[:11], [0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0.05000000074505806])
        self.assertEqual(replies[2]["reward"], -1.0)
        self.assertFalse(replies[2]["terminated"])

    def test_another_version_and_bad_requests_get_error_replies(self):
        replies = converse(Mmdp, {"type": "hello", "protocol": 7})
        self.assertEqual(replies[0]["type"], "error")
        self.assertIn("speaks protocol 1", replies[0]["message"])
        replies = converse(Mmdp, {"type": "hello", "protocol": 1},
                           {"type": "step", "actions": [5, 0]}, {"type": "dance"})
        self.assertEqual([r["type"] for r in replies], ["spec", "error", "error"])
        self.assertIn("two actions in {0, 1, 2}", replies[1]["message"])
        self.assertIn("unknown request type", replies[2]["message"])


class MmdpTest(unittest.TestCase):
    def test_the_optimal_joint_policy_ends_at_step_5(self):
        env = Mmdp(goal_reward=20)
        env.reset(0)
        plan = [(1, 0), (1, 1), (1, 1), (1, 1), (0, 1)]
        rewards = [env.step(list(a))[3] for a in plan]
        self.assertEqual(rewards, [-1, -1, -1, -1, 20])

    def test_both_on_the_rebound_node_go_back(self):
        env = Mmdp()
        env.reset(0)
        env.step([1, 1])
        env.step([1, 1])
        self.assertEqual(env.nodes, [0, 0])


class FakeStarCraft2Env:
    """SMAC's StarCraft2Env interface: 2 agents, episode limit 3."""

    def __init__(self, map_name, seed=None, **kwargs):
        self.map_name, self.seed, self.t = map_name, seed, 0

    def get_env_info(self):
        return {"n_agents": 2, "n_actions": 7, "obs_shape": 4, "state_shape": 5,
                "episode_limit": 3}

    def reset(self):
        self.t = 0

    def step(self, actions):
        self.t += 1
        if self.t == 3:
            return 0.5, True, {"episode_limit": True, "battle_won": False}
        return 1.0, False, {"battle_won": False}

    def get_obs(self):
        return [[float(self.t)] * 4, [0.0] * 4]

    def get_state(self):
        return [0.0] * 5

    def get_avail_actions(self):
        return [[1] * 7, [0, 1, 0, 0, 0, 0, 0]]

    def close(self):
        pass


class SmacAdapterTest(unittest.TestCase):
    def setUp(self):
        smac = types.ModuleType("smac")
        smac.env = types.ModuleType("smac.env")
        smac.env.StarCraft2Env = FakeStarCraft2Env
        sys.modules["smac"], sys.modules["smac.env"] = smac, smac.env

    def tearDown(self):
        del sys.modules["smac"], sys.modules["smac.env"]

    def test_spec_seed_and_the_episode_limit_as_truncation(self):
        from utopia_env.smac import Smac

        env = Smac("3m")
        spec = env.spec()
        self.assertEqual((spec["n_agents"], spec["obs_dim"], spec["state_dim"], spec["n_actions"],
                          spec["episode_limit"], spec["reports_win"]), (2, 4, 5, 7, 3, True))
        env.reset(2 ** 40 + 5)
        self.assertEqual(env.env.seed, (2 ** 40 + 5) % 2 ** 31)  # seeded by the first reset
        first = env.env
        env.reset(9)
        self.assertIs(env.env, first)  # later resets keep the game
        self.assertEqual(env.step([0, 1])[3:6], (1.0, False, False))
        env.step([0, 1])
        obs, state, avail, reward, terminated, truncated, info = env.step([0, 1])
        self.assertEqual((reward, terminated, truncated, info["won"]), (0.5, False, True, False))


class FakeParallelEnv:
    """PettingZoo's parallel API: agent b leaves after step 1; a's obs carries a mask."""

    possible_agents = ["a", "b"]

    class Space:
        def __init__(self, n=None, shape=None):
            self.n, self.shape = n, shape

        def sample(self):
            return [0.0] * self.shape[0]

    def __init__(self):
        self.agents = []

    def action_space(self, agent):
        return self.Space(n=3 if agent == "a" else 2)

    def observation_space(self, agent):
        return self.Space(shape=(2 if agent == "a" else 3,))

    def reset(self, seed=None):
        self.agents, self.t = ["a", "b"], 0
        return {"a": [1.0, 2.0], "b": [3.0, 4.0, 5.0]}, {"a": {"action_mask": [1, 0, 1]}, "b": {}}

    def step(self, actions):
        self.t += 1
        rewards = {a: float(actions[a]) for a in self.agents}
        terms = {a: a == "b" or self.t >= 2 for a in self.agents}
        obs = {a: [9.0] * (2 if a == "a" else 3) for a in self.agents}
        self.agents = [a for a in self.agents if not terms[a]]
        return obs, rewards, terms, {a: False for a in terms}, {}

    def state(self):
        raise NotImplementedError

    def close(self):
        pass


class PettingZooAdapterTest(unittest.TestCase):
    def test_padding_masks_leavers_and_the_team_reward(self):
        from utopia_env.pettingzoo import ParallelEnvAdapter

        env = ParallelEnvAdapter(FakeParallelEnv(), episode_limit=10)
        self.assertEqual(env.spec()["obs_dim"], 3)
        self.assertEqual(env.spec()["n_actions"], 3)
        self.assertEqual(env.spec()["state_dim"], 6)  # no env.state(): observations side by side
        obs, state, avail = env.reset(1)
        self.assertEqual(obs, [[1, 2, 0], [3, 4, 5]])
        self.assertEqual(avail, [[1, 0, 1], [1, 1, 0]])
        obs, state, avail, reward, terminated, truncated, _ = env.step([2, 1])
        self.assertEqual(reward, 1.5)  # mean of 2 and 1
        self.assertFalse(terminated or truncated)
        self.assertEqual(avail[1], [1, 0, 0])  # b left: a no-op only
        self.assertEqual(obs[1], [0, 0, 0])
        obs, state, avail, reward, terminated, truncated, _ = env.step([0, 0])
        self.assertTrue(terminated)
        self.assertFalse(truncated)


if __name__ == "__main__":
    unittest.main()


try:
    import numpy
except ImportError:  # Debian's python3-numpy, which the install step brings
    numpy = None

# A stand-in of gymnasium (make, register, Env with unwrapped) and of SMAClite 2s3z as the
# real package behaves: get_obs() a list of float32 numpy arrays, get_state() one array,
# get_avail_actions() a list of lists, numpy float rewards, SMAC's info keys, and the
# line SMAClite prints on stdout when an env is built without the C++ RVO2 extension.
FAKE_GYMNASIUM = '''
_registry = {}
def register(id, entry_point, **kwargs):
    _registry[id] = entry_point
def make(id, **kwargs):
    import smaclite  # registers its envs
    if id not in _registry:
        raise KeyError("Environment %s doesn't exist" % id)
    return _registry[id](**kwargs)
class Env:
    @property
    def unwrapped(self):
        return self
class spaces:
    pass
'''
FAKE_SMACLITE = '''
import numpy as np
import gymnasium
class Env2s3z(gymnasium.Env):
    n_agents = 5
    def __init__(self, **kwargs):
        print("Using the numpy RVO2 port")
        self.t = 0
    def reset(self, seed=None):
        self.t = 0
        return self.get_obs(), {}
    def get_obs(self):
        return [np.full(6, float(self.t) + i, dtype=np.float32) for i in range(5)]
    def get_state(self):
        return np.arange(9, dtype=np.float32)
    def get_avail_actions(self):
        return [[1] * 11 for _ in range(5)]
    def step(self, actions):
        self.t += 1
        done = self.t >= 2
        info = {"battle_won": done, "dead_allies": 0, "dead_enemies": 5 if done else 0}
        return self.get_obs(), np.float64(1.5), done, False, info
    def close(self):
        pass
gymnasium.register(id="smaclite/2s3z-v0", entry_point=Env2s3z)
'''


@unittest.skipUnless(numpy, "needs numpy (Debian's python3-numpy)")
class SmacliteBridgeTest(unittest.TestCase):
    def setUp(self):
        import tempfile

        self.dir = tempfile.mkdtemp()
        for name, text in (("gymnasium", FAKE_GYMNASIUM), ("smaclite", FAKE_SMACLITE)):
            with open(os.path.join(self.dir, name + ".py"), "w") as f:
                f.write(text)

    def serve(self, *requests, map_name="2s3z"):
        import subprocess

        python_dir = os.path.join(os.path.dirname(__file__), "..", "..", "python")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([self.dir, python_dir]))
        run = subprocess.run([sys.executable, "-m", "utopia_env", "smaclite", "--map", map_name],
                             input="".join(json.dumps(r) + "\n" for r in requests),
                             capture_output=True, text=True, env=env, timeout=60)
        return [json.loads(line) for line in run.stdout.splitlines()], run.stderr

    def test_prints_of_the_env_stay_off_the_protocol_and_arrays_flatten(self):
        replies, stderr = self.serve({"type": "hello", "protocol": PROTOCOL_VERSION},
                                     {"type": "reset", "seed": 3},
                                     {"type": "step", "actions": [1] * 5}, {"type": "close"})
        self.assertEqual([r["type"] for r in replies], ["spec", "reset", "step", "bye"])
        self.assertIn("Using the numpy RVO2 port", stderr)
        spec = replies[0]["spec"]
        self.assertEqual((spec["n_agents"], spec["obs_dim"], spec["state_dim"],
                          spec["n_actions"]), (5, 6, 9, 11))
        self.assertEqual(floats(replies[1]["obs"])[:7], [0.0] * 6 + [1.0])
        self.assertEqual(floats(replies[2]["obs"])[:7], [1.0] * 6 + [2.0])
        self.assertEqual(floats(replies[2]["state"]), [float(i) for i in range(9)])
        self.assertEqual(replies[2]["reward"], 1.5)

    def test_an_unknown_map_is_refused_with_the_known_ones(self):
        replies, _ = self.serve({"type": "hello", "protocol": PROTOCOL_VERSION}, map_name="3m")
        self.assertEqual(replies[0]["type"], "error")
        self.assertIn("no map '3m'", replies[0]["message"])
        self.assertIn("2s3z", replies[0]["message"])


@unittest.skipUnless(numpy, "needs numpy (Debian's python3-numpy)")
class FlattenTest(unittest.TestCase):
    def test_lists_of_numpy_arrays_and_numpy_scalars(self):
        from utopia_env.protocol import flatten

        values = [numpy.array([1, 2], dtype=numpy.float32), numpy.array([[3.5]]), numpy.float64(4)]
        self.assertEqual(flatten(values), [1.0, 2.0, 3.5, 4.0])
        self.assertEqual(base64.b64decode(encode_floats([numpy.zeros(1, numpy.float32)])),
                         b"\x00\x00\x00\x00")
