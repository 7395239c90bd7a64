"""A trained tracker run frame to frame on one stream: the TRACK state of detect-track.

:class:`StreamTracker` holds one stream's network and its state: the template features (computed once,
from the frame and box that start the track, :meth:`~StreamTracker.start`) and the current box (frame
pixels). :meth:`~StreamTracker.step` crops the next frame's search region around the current box (side
``s_x = context_side(w, h) · search / template``, the net's geometry), reads the peak
(:func:`uavfuse.tracker.model.read_peak`, against the current size in crop pixels), maps its box back to
frame pixels and moves the state as SiamCAR does: the centre to the peak box's centre, the size toward the
peak box's by ``lr = SIZE_LR · score`` (SiamCAR's size learning rate; the score is σ(cls)·σ(cen) at the
peak). Frames are H×W×3 uint8 RGB and are normalised as the detector's input.

The opinion: ``verification="peak"`` (the study's) reads the evidence at the peak; ``"verify"`` replaces it
with the verification head's (:mod:`uavfuse.tracker.verify`): the new box's context crop in this frame,
embedded and compared with the template's embedding (the template image at the geometry's ``verify`` side,
taken at the start).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from uavfuse.data.stream import normalise_images, to_image_tensor
from uavfuse.errors import ConfigError
from uavfuse.evidential import Opinion
from uavfuse.tracker.geometry import context_side, crop, to_frame
from uavfuse.tracker.model import SiamTracker, read_peak
from uavfuse.tracker.verify import VerificationHead, reference_crop

SIZE_LR = 0.33
VERIFICATION_STAGE = {"peak": "evidential", "verify": "verify"}
"""The tracker stage whose network each verification runs: ``peak`` reads the evidential stage's evidence
head, ``verify`` the verification head trained after it."""
VERIFICATIONS = tuple(VERIFICATION_STAGE)


class TrackedBox(NamedTuple):
    """The tracker's output on one frame: ``box`` ``[x, y, w, h]`` top-left in frame pixels (the state's
    box after the update), the peak's ``score``, ``belief`` ``(b_uav, b_bg)``, ``u`` and ``sigma2``."""

    box: np.ndarray
    score: float
    belief: tuple[float, float]
    u: float
    sigma2: float


class StreamTracker:
    """One stream's tracker on ``device`` (module docs); :meth:`start` before the first :meth:`step`."""

    def __init__(self, net: SiamTracker, device: torch.device, verification: str = "peak") -> None:
        if verification not in VERIFICATIONS:
            raise ConfigError(f"verification must be one of {VERIFICATIONS}, got {verification!r}")
        if verification == "verify" and net.verifier is None:
            raise ConfigError("verification=verify needs a tracker with the verification head")
        self.net = net.to(device).eval()
        self.device = device
        self.verification = verification
        self.template_features: torch.Tensor | None = None
        self.reference: torch.Tensor | None = None
        self.center = np.zeros(2)
        self.size = np.ones(2)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return normalise_images(to_image_tensor(image)[None].to(self.device))

    @torch.inference_mode()
    def start(self, frame: np.ndarray, box_xywh: np.ndarray) -> None:
        """Take the template from ``frame`` around ``box_xywh`` (top-left ``[x, y, w, h]``, frame pixels)."""
        x, y, w, h = (float(v) for v in box_xywh)
        self.center, self.size = np.array([x + w / 2, y + h / 2]), np.array([max(w, 1.0), max(h, 1.0)])
        geometry = self.net.geometry
        template = self._tensor(crop(frame, tuple(self.center), context_side(*self.size), geometry.template))
        self.template_features = self.net.backbone(template)
        if self.verification == "verify":
            self.reference = VerificationHead.embed(
                self.net.backbone, reference_crop(template, geometry.verify)
            )

    @torch.inference_mode()
    def step(self, frame: np.ndarray) -> TrackedBox:
        """Track into ``frame``: the peak's box, opinion and σ̂², and the state moved there."""
        if self.template_features is None:
            raise RuntimeError("StreamTracker.step before start: no template")
        geometry = self.net.geometry
        side = context_side(*self.size) * geometry.search / geometry.template
        search = crop(frame, tuple(self.center), side, geometry.search)
        scale = geometry.search / side
        previous = torch.as_tensor((self.size * scale)[None], dtype=torch.float32, device=self.device)
        out = read_peak(self.net.track(self.template_features, self._tensor(search)), previous, geometry)
        center = torch.as_tensor(self.center[None], dtype=torch.float32, device=self.device)
        side_t = torch.tensor([side], device=self.device)
        box = to_frame(out.box, center, side_t, geometry.search)[0].double().cpu().numpy()
        score = float(out.score[0])
        lr = SIZE_LR * score
        self.center = (box[:2] + box[2:]) / 2
        self.size = np.maximum((1 - lr) * self.size + lr * (box[2:] - box[:2]), 1.0)
        height, width = frame.shape[:2]
        self.center = np.clip(self.center, 0, [width, height])
        xywh = np.array([*(self.center - self.size / 2), *self.size])
        belief, u = out.belief[0], out.uncertainty[0]
        if self.verification == "verify":
            candidate = self._tensor(
                crop(frame, tuple(self.center), context_side(*self.size), geometry.verify)
            )
            evidence = self.net.verifier(self.reference, VerificationHead.embed(self.net.backbone, candidate))
            opinion = Opinion.from_evidence(evidence[0].float())
            belief, u = opinion.belief, opinion.uncertainty
        return TrackedBox(xywh, score, (float(belief[0]), float(belief[1])), float(u), float(out.sigma2[0]))
