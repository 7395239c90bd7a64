"""Detect-track switching (the study's appendix): the DETECT/TRACK state machine over fused frame
opinions (:mod:`~uavfuse.switching.switcher`) and its per-sequence loop that fuses the detectors' and the
trackers' outputs and switches between them (:mod:`~uavfuse.switching.loop`).

Imports ``fusion`` (the method table it fuses with) and the tracker's runtime types; the detect-track
study and ``streaming`` import it. It is not part of the main evaluation: editing it changes no
evaluation's code version (:mod:`uavfuse.evaluation.version` hashes ``fusion/``, not this room).
"""
