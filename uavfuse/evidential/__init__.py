"""Evidential maths: opinions, fusion operators, EDL and Gaussian losses (pure tensor code, no I/O).

Class order everywhere is ``[uav, background]`` (K = 2); nothing here imports the rest of uavfuse.
Invalid input raises ``ValueError`` with a message naming the value and what is wrong.
"""

from uavfuse.evidential.encoding import ENCODINGS, encode_opinion, objectness_encoding
from uavfuse.evidential.fusion import agreement, conflict, fuse
from uavfuse.evidential.gate import GateMLP, gated_fusion
from uavfuse.evidential.losses import EDL_FORMS, dirichlet_kl_to_uniform, edl_loss, gaussian_nll
from uavfuse.evidential.opinion import Opinion, mass_tolerance
from uavfuse.evidential.schedule import kl_annealing_weight

__all__ = [
    "EDL_FORMS",
    "ENCODINGS",
    "GateMLP",
    "Opinion",
    "agreement",
    "conflict",
    "dirichlet_kl_to_uniform",
    "edl_loss",
    "encode_opinion",
    "fuse",
    "gated_fusion",
    "gaussian_nll",
    "kl_annealing_weight",
    "mass_tolerance",
    "objectness_encoding",
]
