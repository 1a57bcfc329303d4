"""python3 -m utopia_env <adapter> [options]: serve one environment on stdin/stdout.

  mmdp        [--goal-reward 20] [--episode-limit 20] [--step-delay-ms 0] [--nan-after-steps 0]
              [--spawn-grandchild PIDFILE]
  smac        --map 3m [--kwargs JSON]           (StarCraft II and the smac package)
  smaclite    --map 3m [--episode-limit N] [--kwargs JSON]
  pettingzoo  --module pettingzoo.mpe.simple_spread_v3 --episode-limit 25
              [--team-reward mean|sum] [--kwargs JSON]
"""

import argparse
import io
import json
import os
import signal
import subprocess
import sys

from .server import serve


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m utopia_env", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="adapter", required=True)
    mmdp = sub.add_parser("mmdp")
    mmdp.add_argument("--goal-reward", type=int, default=20)
    mmdp.add_argument("--episode-limit", type=int, default=20)
    mmdp.add_argument("--step-delay-ms", type=float, default=0.0,
                      help="sleep this long per step (a stand-in for a slow simulator)")
    mmdp.add_argument("--nan-after-steps", type=int, default=0,
                      help="send a NaN observation from this step on (tests of the framework)")
    mmdp.add_argument("--spawn-grandchild", metavar="PIDFILE", default=None,
                      help="start a long `sleep` of its own and write its PID here, as a "
                           "simulator process would be (tests of the framework)")
    smac = sub.add_parser("smac")
    smac.add_argument("--map", required=True)
    smac.add_argument("--kwargs", default="{}", help="StarCraft2Env keyword arguments (JSON)")
    lite = sub.add_parser("smaclite")
    lite.add_argument("--map", required=True)
    lite.add_argument("--episode-limit", type=int, default=None)
    lite.add_argument("--kwargs", default="{}", help="gymnasium.make keyword arguments (JSON)")
    zoo = sub.add_parser("pettingzoo")
    zoo.add_argument("--module", required=True, help="a module with parallel_env(**kwargs)")
    zoo.add_argument("--episode-limit", type=int, required=True)
    zoo.add_argument("--team-reward", choices=["mean", "sum"], default="mean")
    zoo.add_argument("--kwargs", default="{}", help="parallel_env keyword arguments (JSON)")
    args = parser.parse_args(argv)
    _end_group_on_sigterm()

    # The protocol gets a private duplicate of stdout; file descriptor 1 and sys.stdout
    # then point at stderr before any env is imported or built, so whatever an env prints
    # (SMAClite's "Using the numpy RVO2 port", SMAC's and pysc2's logs) never reaches
    # the protocol stream.
    sys.stdout.flush()
    protocol_out = io.TextIOWrapper(os.fdopen(os.dup(1), "wb"), encoding="utf-8",
                                    line_buffering=False)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    if args.adapter == "mmdp":
        from .mmdp import Mmdp

        if args.spawn_grandchild:
            sleeper = subprocess.Popen(["sleep", "3600"])
            with open(args.spawn_grandchild, "w") as f:
                f.write("%d\n" % sleeper.pid)

        make = lambda: Mmdp(args.goal_reward, args.episode_limit, args.step_delay_ms,  # noqa
                            args.nan_after_steps)
    elif args.adapter == "smac":
        from .smac import Smac

        make = lambda: Smac(args.map, **json.loads(args.kwargs))  # noqa: E731
    elif args.adapter == "smaclite":
        from .smaclite import Smaclite

        make = lambda: Smaclite(args.map, args.episode_limit, **json.loads(args.kwargs))  # noqa
    else:
        from .pettingzoo import make as make_zoo

        make = lambda: make_zoo(args.module, args.episode_limit, args.team_reward,  # noqa
                                **json.loads(args.kwargs))
    serve(make, stdout=protocol_out)
    return 0


def _end_group_on_sigterm():
    """utopia starts this server as the leader of its own process group and sends it
    SIGTERM when utopia itself dies (PR_SET_PDEATHSIG): the whole group then goes,
    with whatever the env started (StarCraft II under SMAC)."""
    if os.getpgrp() != os.getpid():
        return  # started by hand from a shell: its group is not ours to end

    def end_group(signum, frame):
        os.killpg(os.getpgrp(), signal.SIGKILL)

    signal.signal(signal.SIGTERM, end_group)


if __name__ == "__main__":
    sys.exit(main())
