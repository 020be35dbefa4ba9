"""Task "distribute", version 0: retired. Its functions raise an error that names the current version and
what changed (docs/distribute.md, version history)."""

from .envs.registration import retired

parallel_env = raw_env = env = retired("distribute", 0)
