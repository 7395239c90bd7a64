"""The local tracking branch of detect-track (the study's appendix): a SiamCAR-style anchor-free tracker with
the detector's Gaussian and evidential heads. :mod:`~uavfuse.tracker.geometry`: crops, the score map's
cells, the peak; :mod:`~uavfuse.tracker.model`: the network and the frame-level output at the peak.
Imports point one way: ``tracker`` imports ``detector`` (the backbone, σ̂²) and ``evidential``."""
