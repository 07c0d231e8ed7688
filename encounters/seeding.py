"""The seeding rule (DESIGN.md section 3): one SeedSequence per run, one Generator per component.

``SeedSequence(card.seed, spawn_key=(run_index,))`` is spawned into a fixed, ordered list of
children; each component takes its own, so adding draws to one never shifts another's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from encounters.cards import Card, with_value

COMPONENTS = ("randomise", "perception", "intruder_turbulence", "ownship_turbulence", "spare")


@dataclass(frozen=True)
class RunSeeds:
    """The generators of one run, one per component (see :data:`COMPONENTS`)."""

    seed: int
    run_index: int
    randomise: np.random.Generator
    perception: np.random.Generator
    intruder_turbulence_seed: int
    ownship_turbulence_seed: int


def run_seeds(seed: int, run_index: int) -> RunSeeds:
    """Spawn the components' generators of run ``run_index`` of a card seeded ``seed``."""
    children = np.random.SeedSequence(seed, spawn_key=(run_index,)).spawn(len(COMPONENTS))
    return RunSeeds(
        seed=seed,
        run_index=run_index,
        randomise=np.random.Generator(np.random.PCG64(children[0])),
        perception=np.random.Generator(np.random.PCG64(children[1])),
        intruder_turbulence_seed=int(children[2].generate_state(1)[0] % 2**31),
        ownship_turbulence_seed=int(children[3].generate_state(1)[0] % 2**31),
    )


def randomise(card: Card, rng: np.random.Generator) -> Card:
    """Draw every ``[randomise]`` value of the card (in sorted key order) into a copy of it."""
    for path, dist in card.randomise:
        if dist.distribution == "uniform":
            value = float(rng.uniform(dist.low, dist.high))
        else:
            value = float(np.clip(rng.normal(dist.mean, dist.std), dist.low, dist.high))
        card = with_value(card, path, value)
    return dataclasses.replace(card, randomise=())
