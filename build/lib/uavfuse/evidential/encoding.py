"""Frame-opinion encodings of DESIGN.md §3 "Opinion encoding" (beyond the study).

``encoding=vacuous`` (the study): the opinion as recorded (a stream without a detection contributes
``Opinion.vacuous``). ``encoding=objectness`` is :func:`objectness_encoding`. :func:`encode_opinion`
dispatches on the name, so the evaluation, the bench and the gate's training data encode alike.
"""

from __future__ import annotations

import torch
from torch import Tensor

from uavfuse.evidential.opinion import Opinion

ENCODINGS = ("vacuous", "objectness")


def encode_opinion(opinion: Opinion, objectness: Tensor, detected: Tensor, encoding: str) -> Opinion:
    """A stream's frame opinion under ``encoding`` (one of :data:`ENCODINGS`); ``objectness`` may be
    NaN where not ``detected``. Raises ``ValueError`` for an unknown encoding."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown opinion encoding {encoding!r}; expected one of {ENCODINGS}")
    if encoding == "vacuous":
        return opinion
    return objectness_encoding(opinion, torch.where(detected, objectness, 1.0), detected)


def objectness_encoding(opinion: Opinion, objectness: Tensor, detected: Tensor) -> Opinion:
    """Move the non-objectness share of the UAV belief into background belief on detected frames.

    Where ``detected``: ``b_uav' = o * b_uav``, ``b_bg' = b_bg + (1 - o) * b_uav``, ``u' = u``;
    elsewhere the opinion is returned as given (the vacuous opinion of a missed frame stays vacuous).
    ``opinion``: K = 2, class order ``[uav, background]``, batch shape ``[...]``; ``objectness``:
    ``[...]`` floating, in [0, 1] on detected frames (any value, NaN included, is ignored on the
    others); ``detected``: ``[...]`` bool. Mass is conserved, so the result is a valid opinion.
    Raises ``ValueError`` on a wrong K, shape, dtype or an objectness outside [0, 1].
    """
    if opinion.num_classes != 2:
        raise ValueError(
            f"objectness encoding needs K = 2 ([uav, background]), got K = {opinion.num_classes}"
        )
    if not isinstance(detected, Tensor) or detected.dtype != torch.bool:
        raise ValueError(f"detected must be a bool tensor, got {getattr(detected, 'dtype', type(detected))}")
    if not isinstance(objectness, Tensor) or not objectness.is_floating_point():
        raise ValueError(
            f"objectness must be a floating tensor, got {getattr(objectness, 'dtype', objectness)}"
        )
    for name, value in (("objectness", objectness), ("detected", detected)):
        if value.shape != opinion.batch_shape:
            raise ValueError(
                f"{name} has shape {tuple(value.shape)}, "
                f"the opinion's batch shape is {tuple(opinion.batch_shape)}"
            )
    o = torch.where(detected, objectness, 1).to(opinion.dtype)
    if not bool(((o >= 0) & (o <= 1)).all()):
        raise ValueError("objectness of a detected frame must lie in [0, 1] (got a value outside, or NaN)")
    b_uav, b_bg = opinion.belief.unbind(dim=-1)
    moved = (1 - o) * b_uav
    belief = torch.stack((b_uav - moved, b_bg + moved), dim=-1)
    return Opinion._trusted(belief, opinion.uncertainty)
