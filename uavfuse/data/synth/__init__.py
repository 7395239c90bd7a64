"""Synthetic Anti-UAV RGB-T generator: the stand-in for the real benchmark, in the same layout.

``generate_dataset(cfg, root)`` writes ``<root>/{train,val,test}/<sequence>/{infrared,visible}.{mp4,json}``
plus ``attributes.csv`` and ``synth.json`` (``writer``); ``generate_sequence(cfg, split, index)`` makes
one sequence in memory (``render=False``: labels only). One world trajectory is seen by two
unregistered cameras with their own field of view, offset and resolution (``geometry``); the planner
(``trajectory``) times out-of-view and occlusion events to the frame; labels and attribute flags are
measured on what is rendered (``labels``); ``scene`` and ``render`` draw the imagery. All knobs:
``config.SynthConfig`` (Hydra presets ``conf/synth/{tiny,default,paper}.yaml``, CLI ``uavfuse data synth``).

Importing this package loads only ``config`` (what a study's config composes with); the generator's
names are exported lazily, on first access.
"""

from uavfuse.data.synth.config import SynthConfig, config_hash, validate_config
from uavfuse.lazy import lazy_exports

_LAZY = {
    "ModalityLabels": "uavfuse.data.synth.labels",
    "SynthSequence": "uavfuse.data.synth.sequence",
    "generate_sequence": "uavfuse.data.synth.sequence",
    "sequence_name": "uavfuse.data.synth.sequence",
    "SynthSummary": "uavfuse.data.synth.writer",
    "generate_dataset": "uavfuse.data.synth.writer",
}

__getattr__ = lazy_exports(__name__, _LAZY)


__all__ = [
    "ModalityLabels",
    "SynthConfig",
    "SynthSequence",
    "SynthSummary",
    "config_hash",
    "generate_dataset",
    "generate_sequence",
    "sequence_name",
    "validate_config",
]
