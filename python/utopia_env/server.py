"""The protocol loop around an adapter.

An adapter is an object with
  spec() -> dict: name, n_agents, obs_dim, state_dim, n_actions, episode_limit and,
      where known, obs_features, state_features, reports_win, reports_end_step,
      optimal_end_step, agent_unit_types;
  reset(seed) -> (obs, state, avail): obs n_agents x obs_dim, state state_dim,
      avail n_agents x n_actions (0/1);
  step(actions) -> (obs, state, avail, reward, terminated, truncated, info);
  close().
"""

import sys
import traceback

from . import PROTOCOL_VERSION
from .protocol import encode_flags, encode_floats, read_message, write_message


def _arrays(obs, state, avail):
    return {"obs": encode_floats(obs), "state": encode_floats(state), "avail": encode_flags(avail)}


def serve(make_adapter, stdin=None, stdout=None):
    """Answers requests until `close` or the end of input. The adapter is built only
    after the handshake's version check, so a mismatch costs nothing."""
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    adapter = None
    try:
        while True:
            message = read_message(stdin)
            if message is None:
                return
            kind = message.get("type")
            try:
                if kind == "hello":
                    if message.get("protocol") != PROTOCOL_VERSION:
                        raise ValueError(
                            "this server speaks protocol %d, the framework %r"
                            % (PROTOCOL_VERSION, message.get("protocol")))
                    adapter = make_adapter()
                    write_message(stdout, {"type": "spec", "protocol": PROTOCOL_VERSION,
                                           "spec": adapter.spec()})
                elif kind == "reset":
                    reply = {"type": "reset"}
                    reply.update(_arrays(*adapter.reset(int(message["seed"]))))
                    write_message(stdout, reply)
                elif kind == "step":
                    obs, state, avail, reward, terminated, truncated, info = adapter.step(
                        [int(a) for a in message["actions"]])
                    reply = {"type": "step", "reward": float(reward),
                             "terminated": bool(terminated), "truncated": bool(truncated),
                             "info": _plain(info)}
                    reply.update(_arrays(obs, state, avail))
                    write_message(stdout, reply)
                elif kind == "close":
                    write_message(stdout, {"type": "bye"})
                    return
                else:
                    raise ValueError("unknown request type %r" % (kind,))
            except Exception as error:  # reported to the framework, which stops the run
                traceback.print_exc(file=sys.stderr)
                write_message(stdout, {"type": "error",
                                       "message": "%s: %s" % (type(error).__name__, error)})
    finally:
        if adapter is not None:
            adapter.close()


def _plain(info):
    """The JSON-serialisable part of an info dict (numpy scalars become Python ones)."""
    out = {}
    for key, value in (info or {}).items():
        if hasattr(value, "item"):
            value = value.item()
        if isinstance(value, (bool, int, float, str)) or value is None:
            out[str(key)] = value
    return out
