"""The wire format: one JSON object per line; arrays as base64 of little-endian float32
(observations, state) or of bytes (available actions), or as plain JSON lists."""

import array
import base64
import json
import sys


def flatten(values):
    """A flat list of Python numbers from nested lists, tuples, numpy arrays, lists of
    numpy arrays (SMAC's and SMAClite's get_obs()) and numpy scalars."""
    out = []
    stack = [values]
    while stack:
        v = stack.pop()
        if hasattr(v, "ravel"):  # a numpy array or scalar, without importing numpy
            out.extend(v.ravel().tolist())
        elif isinstance(v, (list, tuple)):
            stack.extend(reversed(v))
        else:
            out.append(v)
    return out


def encode_floats(values):
    """Base64 of little-endian float32."""
    data = array.array("f", [float(v) for v in flatten(values)])
    if sys.byteorder != "little":
        data.byteswap()
    return base64.b64encode(data.tobytes()).decode("ascii")


def encode_flags(values):
    """Base64 of one byte (0 or 1) per value."""
    return base64.b64encode(bytes(1 if v else 0 for v in flatten(values))).decode("ascii")


def read_message(stream):
    """The next message, or None at the end of input."""
    line = stream.readline()
    if not line:
        return None
    return json.loads(line)


def write_message(stream, message):
    stream.write(json.dumps(message, separators=(",", ":")) + "\n")
    stream.flush()
