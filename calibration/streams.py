"""The seed streams of one environment of a run (paper Theorem 3: independent environments).

Environment ``i`` of a run with root seed ``seed`` uses
``np.random.SeedSequence(seed, spawn_key=(*root, i))`` — the same as
``np.random.SeedSequence(seed).spawn(R)[i]`` for calibration (``root = ()``); validation runs use
``root = (2**31,)``, disjoint from every calibration environment — and one child stream
(``spawn_key=(*root, i, stream, ...)``) per role: the family's draw (:data:`SCENE_STREAM`), the
reference search (:data:`REFERENCE_STREAM`), the closed-loop episode (:data:`EPISODE_STREAM`),
the percentile solve of each ``N_p`` (``(PERCENTILE_STREAM, N_p)``), the dense check
(:data:`DENSE_STREAM`) and the closed-loop step draw (:data:`STEP_STREAM`). Results therefore
depend on ``(seed, i)`` only, never on workers, batches or executors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["VALIDATION_KEY", "SCENE_STREAM", "REFERENCE_STREAM", "EPISODE_STREAM",
           "PERCENTILE_STREAM", "DENSE_STREAM", "STEP_STREAM", "EnvironmentStreams"]

VALIDATION_KEY = 2**31
"""First spawn-key word of validation environments (calibration uses indices < 2**31)."""

SCENE_STREAM = 0
"""Child stream of an environment's SeedSequence: the family's draw (scene, scenario)."""
REFERENCE_STREAM = 1
"""Child stream: the reference search."""
EPISODE_STREAM = 2
"""Child stream: the closed-loop episode (environment reset seed; ``(2, N_p)``: its driver)."""
PERCENTILE_STREAM = 3
"""Child stream: the percentile solve (``(3, N_p)``)."""
DENSE_STREAM = 4
"""Child stream: the dense check."""
STEP_STREAM = 5
"""Child stream: the draw of the closed-loop step at which the problem is posed."""


@dataclass(frozen=True)
class EnvironmentStreams:
    """The streams of environment ``index`` of a run with root ``seed`` and spawn-key prefix
    ``root`` (what a family's ``pose`` draws from)."""

    seed: int
    root: tuple[int, ...]
    index: int

    def seed_sequence(self, *stream: int) -> np.random.SeedSequence:
        """``SeedSequence(seed, spawn_key=(*root, index, *stream))``."""
        return np.random.SeedSequence(self.seed, spawn_key=(*self.root, self.index, *stream))

    def generator(self, *stream: int) -> np.random.Generator:
        """A generator on :meth:`seed_sequence`."""
        return np.random.default_rng(self.seed_sequence(*stream))
