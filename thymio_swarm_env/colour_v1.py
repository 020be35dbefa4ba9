"""Task "colour", version 1: retired. Its functions raise an error that names the current version and
what changed (docs/colour.md, version history)."""

from .envs.registration import retired

parallel_env = raw_env = env = retired("colour", 1)
