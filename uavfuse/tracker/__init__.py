"""The local tracking branch of detect-track (the study's appendix): a SiamCAR-style anchor-free tracker with
the detector's Gaussian and evidential heads. :mod:`~uavfuse.tracker.geometry`: crops, the score map's
cells, the peak; :mod:`~uavfuse.tracker.model`: the network and the frame-level output at the peak;
:mod:`~uavfuse.tracker.runtime`: one stream's tracker from frame to frame; :mod:`~uavfuse.tracker.pairs`
and :mod:`~uavfuse.tracker.loss`: training data, targets and losses (the stage is
``uavfuse.stages.tracker``). Imports point one way: ``tracker`` imports ``detector`` (the backbone, σ̂²),
``evidential`` and ``data`` (frames for training pairs)."""
