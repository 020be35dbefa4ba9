"""The seed plan: which seed draws the rows of each purpose in a reproduction seeded `seed`.

A row (its robots, goals, noise) is drawn from a (seed, run) pair, so two purposes that use
different seeds never share a row. Every seed a reproduction draws rows from comes from here, in
disjoint ranges:

| purpose                            | seed                             | range                     |
| ---------------------------------- | -------------------------------- | ------------------------- |
| demonstrations (train, val, test)  | `seed`                           | 0 ... 9,999               |
| closed-loop evaluation             | `seed + 10,000`                  | 10,000 ... 19,999         |
| DAgger's validation rows           | `20,000 + seed * MAX_ROUNDS`     | 20,000 ... 1,019,999      |
| DAgger round k (1 ... 99)          | `20,000 + seed * MAX_ROUNDS + k` | (the same block)          |
| MAPPO's training rows              | `1,020,000 + seed`               | 1,020,000 ... 1,029,999   |
| MAPPO's validation rows            | `1,030,000 + seed`               | 1,030,000 ... 1,039,999   |
| studies' held-out rows (studies/)  | `seed + HELD_OUT + 10,000`       | 10,100 ... 10,199         |

The studies choose settings on held-out rows (seeds 0 ... HELD_OUT - 1): the evaluation rows of
seed + HELD_OUT, which no reproduction of seeds 0 ... HELD_OUT - 1 runs.

The demonstrations, evaluation and DAgger rows are where they have always been, so datasets and imitation results do not move.
MAPPO's rows moved in results format 2 (docs/reproduction.md#the-seed-plan): it used to train on the
demonstrations' seed and validate on `seed + 20,000`, which is DAgger's block (seed 1's MAPPO
validation rows were seed 0's DAgger round 1).
"""

from __future__ import annotations

#: Seeds of a reproduction: 0 ... SEEDS - 1.
SEEDS = 10_000
#: The DAgger rounds a seed has room for (k = 0 is its validation).
MAX_ROUNDS = 100

DEMONSTRATIONS = 0
EVALUATION = DEMONSTRATIONS + SEEDS
DAGGER = EVALUATION + SEEDS
RL_TRAINING = DAGGER + SEEDS * MAX_ROUNDS
RL_VALIDATION = RL_TRAINING + SEEDS
#: The first seed past the plan.
END = RL_VALIDATION + SEEDS
#: The studies' held-out rows are the evaluation rows of seed + HELD_OUT.
HELD_OUT = 100


def check_seed(seed: int) -> int:
    """`seed` if it is a seed of a reproduction, an integer in 0 ... SEEDS - 1; else ValueError."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEEDS:
        raise ValueError(
            f"seed must be an integer in 0 ... {SEEDS - 1} (so that no seed's evaluation rows, "
            f"seed + {EVALUATION}, are another seed's demonstrations), got {seed!r}"
        )
    return seed


def demonstrations(seed: int) -> int:
    """The seed of the demonstrations (all three splits) of a reproduction seeded `seed`."""
    return DEMONSTRATIONS + check_seed(seed)


def evaluation(seed: int) -> int:
    """The seed of the closed-loop rows every controller of a reproduction seeded `seed` is scored on."""
    return EVALUATION + check_seed(seed)


def dagger_round(seed: int, k: int) -> int:
    """The seed of the rows (and noise, and expert/learner draws) of DAgger round `k` (1 ... MAX_ROUNDS - 1)."""
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k < MAX_ROUNDS:
        raise ValueError(f"k must be a DAgger round, an integer in 1 ... {MAX_ROUNDS - 1}, got {k!r}")
    return DAGGER + check_seed(seed) * MAX_ROUNDS + k


def dagger_validation(seed: int) -> int:
    """The seed of the rows DAgger picks its best round on: the slot of round 0, which no round collects."""
    return DAGGER + check_seed(seed) * MAX_ROUNDS


def rl_training(seed: int) -> int:
    """The seed of the rows MAPPO trains on."""
    return RL_TRAINING + check_seed(seed)


def rl_validation(seed: int) -> int:
    """The seed of the rows MAPPO keeps its best weights on."""
    return RL_VALIDATION + check_seed(seed)


def held_out(seed: int) -> int:
    """The seed of the rows the studies (studies/) choose settings on, for seeds 0 ... HELD_OUT - 1:
    the evaluation rows of seed + HELD_OUT, apart from the evaluation rows of those seeds."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < HELD_OUT:
        raise ValueError(f"seed must be an integer in 0 ... {HELD_OUT - 1} for held-out rows, got {seed!r}")
    return evaluation(seed + HELD_OUT)
