"""How the per-environment streams of a run relate (issue 24's N_p = 300 investigation).

numpy's SeedSequence is re-implemented (:func:`pool`) and checked against ``SeedSequence.pool``.
For a validation environment the entropy words are ``(seed, 0, 0, 0, 2**31, j)`` and then the
role's words (scene ``0``, controller ``3, N_p``); after the ``j`` word every further word is
mixed into each pool word separately, with a constant. So the controller stream's pool is
``B(scene pool)`` for one fixed, word-wise bijection ``B``, the same for every seed and every
``j``: each environment's (scene, controller) pair is built the same way; the seed and ``j``
only choose the scene pool. Any dependence the construction put between a scene and its
controller stream would therefore be the same in every validation run, on average.

Run: ``python reproduction/np300/seed_sequence_structure.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

M = 0xFFFFFFFF
INIT_A, MULT_A, MIX_L, MIX_R = 0x43B0D7E5, 0x931E8875, 0xCA01F9DD, 0x4973F715
INV_L = pow(MIX_L, -1, 2**32)


def _hashmix(value: int, const: int) -> tuple[int, int]:
    """numpy's ``hashmix``: the hashed value and the next hash constant."""
    value = (value ^ const) & M
    const = (const * MULT_A) & M
    value = (value * const) & M
    return value ^ (value >> 16), const


def _mix(x: int, y: int) -> int:
    r = (MIX_L * x - MIX_R * y) & M
    return r ^ (r >> 16)


def pool(words: Sequence[int]) -> list[int]:
    """``SeedSequence.mix_entropy`` of 32-bit entropy words into the 4-word pool."""
    h, mx = INIT_A, []
    for i in range(4):
        v, h = _hashmix(words[i] if i < len(words) else 0, h)
        mx.append(v)
    for s in range(4):
        for d in range(4):
            if s != d:
                v, h = _hashmix(mx[s], h)
                mx[d] = _mix(mx[d], v)
    for s in range(4, len(words)):
        for d in range(4):
            v, h = _hashmix(words[s], h)
            mx[d] = _mix(mx[d], v)
    return mx


def suffix_maps(n_before: int, suffix: Sequence[int]
                ) -> tuple[Callable[[list[int]], list[int]], Callable[[list[int]], list[int]]]:
    """The word-wise map (and its inverse) that mixes the constant words ``suffix`` into a pool
    after ``n_before`` entropy words (>= 4)."""
    h = INIT_A
    for _ in range(4 + 12 + 4 * (n_before - 4)):  # the hashmix calls made before the suffix
        h = (h * MULT_A) & M
    ys = []
    for w in suffix:
        row = []
        for _ in range(4):
            v, h = _hashmix(w, h)
            row.append(v)
        ys.append(row)

    def forward(p: list[int]) -> list[int]:
        out = list(p)
        for y in ys:
            out = [_mix(out[d], y[d]) for d in range(4)]
        return out

    def inverse(p: list[int]) -> list[int]:
        out = list(p)
        for y in reversed(ys):
            out = [(((o ^ (o >> 16)) + MIX_R * y[d]) * INV_L) & M for d, o in enumerate(out)]
        return out

    return forward, inverse


def main() -> None:
    ok = all(pool([s, 0, 0, 0, *k]) == np.random.SeedSequence(s, spawn_key=k).pool.tolist()
             for s in (60606, 70707, 11111) for j in (0, 1, 17, 4999)
             for k in ((2**31, j, 0), (2**31, j, 3, 300), (j, 0), (j, 3, 300), (2**31, j, 1)))
    print("re-implementation matches SeedSequence.pool:", ok)
    _, scene_inverse = suffix_maps(6, (0,))
    controller, _ = suffix_maps(6, (3, 300))
    rng = np.random.default_rng(1)
    good = 0
    for _ in range(2000):
        seed, j = int(rng.integers(0, 2**32)), int(rng.integers(0, 5000))
        scene = np.random.SeedSequence(seed, spawn_key=(2**31, j, 0)).pool.tolist()
        mine = np.random.SeedSequence(seed, spawn_key=(2**31, j, 3, 300)).pool.tolist()
        good += controller(scene_inverse(scene)) == mine
    print(f"controller pool == B(scene pool), one fixed word-wise B: {good} of 2000 random "
          "(seed, j)")


if __name__ == "__main__":
    main()
