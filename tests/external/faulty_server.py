"""A deliberately broken external-env server for utopia's bridge tests: the Python mmdp
served correctly until the fault, which strikes at the request named by --at (the
--after'th of its kind, counting from 0).

  --fault crash      writes a line to stderr and exits with status 3
  --fault hang       stops answering (sleeps)
  --fault malformed  answers a line that is not JSON
  --fault version    (at hello) claims protocol version 99
  --fault wrong_size answers an observation one value short
  --fault error      answers {"type": "error"}
  --fault ignore_close  (at close) never exits: must be killed
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))

from utopia_env.mmdp import Mmdp  # noqa: E402
from utopia_env.protocol import encode_flags, encode_floats, read_message, write_message  # noqa


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--fault", required=True)
    parser.add_argument("--at", default="step", choices=["hello", "reset", "step", "close"])
    parser.add_argument("--after", type=int, default=0)
    args = parser.parse_args()
    env = Mmdp()
    seen = {"hello": 0, "reset": 0, "step": 0, "close": 0}
    while True:
        message = read_message(sys.stdin)
        if message is None:
            return 0
        kind = message["type"]
        strike = kind == args.at and seen[kind] == args.after
        seen[kind] += 1
        if strike:
            if args.fault == "crash":
                sys.stderr.write("faulty_server: crashing on purpose at %s\n" % kind)
                sys.stderr.flush()
                os._exit(3)
            if args.fault == "hang":
                sys.stderr.write("faulty_server: hanging on purpose\n")
                sys.stderr.flush()
                time.sleep(3600)
            if args.fault == "malformed":
                sys.stdout.write("this is not json\n")
                sys.stdout.flush()
                continue
            if args.fault == "error":
                write_message(sys.stdout, {"type": "error", "message": "the env broke on purpose"})
                continue
            if args.fault == "ignore_close":
                signal_proof_sleep()
        if kind == "hello":
            version = 99 if strike and args.fault == "version" else 1
            write_message(sys.stdout, {"type": "spec", "protocol": version, "spec": env.spec()})
        elif kind == "close":
            write_message(sys.stdout, {"type": "bye"})
            return 0
        else:
            if kind == "reset":
                obs, state, avail = env.reset(message["seed"])
                reply = {"type": "reset"}
            else:
                obs, state, avail, reward, terminated, truncated, info = env.step(
                    message["actions"])
                reply = {"type": "step", "reward": reward, "terminated": terminated,
                         "truncated": truncated, "info": info}
            if strike and args.fault == "wrong_size":
                obs = [v for row in obs for v in row][:-1]
            reply.update({"obs": encode_floats(obs), "state": encode_floats(state),
                          "avail": encode_flags(avail)})
            write_message(sys.stdout, reply)


def signal_proof_sleep():
    import signal

    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    sys.stdin.close()
    while True:
        time.sleep(3600)


if __name__ == "__main__":
    sys.exit(main())
