"""The step-to-snippet stream: which snippets a step trains on, as a pure function.

Step ``k`` of a batch size ``B`` takes the samples ``k B .. k B + B - 1`` of an endless
sequence of epochs, each epoch a seeded permutation of the snippets. So the data position
a checkpoint needs is the step itself, and a resumed run sees exactly the batches of an
uninterrupted one. (``grain`` offers checkpointable iterators too; a pure function of the
step needs no iterator state at all, so we do without it.)
"""

from __future__ import annotations

import numpy as np


def sample_indices(seed: int, step: int, batch_size: int, n: int) -> np.ndarray:
    """The ``batch_size`` snippet indices of ``step``: consecutive positions in a stream of
    seeded permutations of ``range(n)`` (one per epoch)."""
    positions = step * batch_size + np.arange(batch_size)
    epochs, offsets = np.divmod(positions, n)
    out = np.empty(batch_size, np.int64)
    for e in np.unique(epochs):
        perm = np.random.default_rng([seed, int(e)]).permutation(n)
        out[epochs == e] = perm[offsets[epochs == e]]
    return out
