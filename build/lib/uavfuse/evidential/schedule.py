"""KL-annealing schedule of the evidential stage (DESIGN.md §3: ``kl_weight = min(1, epoch / 10)``)."""

from __future__ import annotations

import math


def kl_annealing_weight(epoch: int | float, anneal_epochs: int | float = 10) -> float:
    """``min(1, epoch / anneal_epochs)`` for ``epoch >= 0`` (fractional epochs and spans allowed).

    ``anneal_epochs = 0`` means no annealing (weight 1 from the start). Raises ``ValueError`` for a
    negative or non-finite ``epoch`` or a negative ``anneal_epochs``.
    """
    if isinstance(epoch, bool) or not isinstance(epoch, int | float) or not math.isfinite(epoch) or epoch < 0:
        raise ValueError(f"epoch must be a finite number >= 0, got {epoch!r}")
    if (
        isinstance(anneal_epochs, bool)
        or not isinstance(anneal_epochs, int | float)
        or not math.isfinite(anneal_epochs)
        or anneal_epochs < 0
    ):
        raise ValueError(f"anneal_epochs must be a finite number >= 0, got {anneal_epochs!r}")
    if anneal_epochs == 0:
        return 1.0
    return min(1.0, float(epoch) / anneal_epochs)
