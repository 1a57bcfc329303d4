"""A minimal stand-in of gymnasium (not a Debian package) with what SMAClite uses:
register/make with "module:Class" entry points and default kwargs, Env with unwrapped,
spaces, utils.seeding. For running SMAClite's own source behind the bridge here:
  PYTHONPATH=tests/external/gymnasium_standin:<smaclite checkout> python3 -m utopia_env smaclite --map 2s3z
"""

import importlib

from . import spaces  # noqa: F401
from . import utils  # noqa: F401

_registry = {}


def register(id, entry_point, kwargs=None, **_):
    _registry[id] = (entry_point, dict(kwargs or {}))


def make(id, **kwargs):
    if id not in _registry:
        raise KeyError("Environment %s doesn't exist" % id)
    entry_point, defaults = _registry[id]
    if isinstance(entry_point, str):
        module, name = entry_point.split(":")
        entry_point = getattr(importlib.import_module(module), name)
    return entry_point(**dict(defaults, **kwargs))


class Env:
    @property
    def unwrapped(self):
        return self

    def close(self):
        pass
