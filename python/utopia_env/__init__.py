"""Servers that expose an environment to utopia's `external` env.

utopia starts `python3 -m utopia_env <adapter> [options]` as a child process and speaks
the protocol of docs/external_protocol.md over its stdin and stdout. The core (this
package without its adapters' env packages) needs only the standard library.
"""

PROTOCOL_VERSION = 1
