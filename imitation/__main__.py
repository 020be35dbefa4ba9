"""`python -m imitation`: the `thymio-swarm` command."""

import sys

from .cli import main

sys.exit(main())
