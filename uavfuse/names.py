"""The study's names, defined once: its modalities, splits and methods, and their orders.

The lowest module of the package (it imports nothing): the reader, the generator, the fusion, the
evaluation, the reports and the studies all take these tuples from here.
"""

MODALITIES = ("infrared", "visible")  # the Anti-UAV release's streams, in its order
SHORT_NAMES = {"infrared": "IR", "visible": "RGB"}  # how tables, logs and frames name the modalities
FUSION_ORDER = ("visible", "infrared")  # the order streams are fused in (DMS ties go to the first)

SPLITS = ("train", "val", "test")
EVAL_SPLITS = ("val", "test")  # what an evaluation scores: θ_cls is calibrated on val, applied on test

STREAM_METHODS = {"ir": "infrared", "rgb": "visible"}  # the single-stream methods and their stream
BELIEF_FUSION = ("naive", "abf", "dbf", "dbf_doc")  # the fusion operators of uavfuse.evidential.fuse
METHODS = ("ir", "rgb", *BELIEF_FUSION, "gated", "dms")  # every method, in the method table's order
REPORT_ORDER = ("ir", "rgb", "abf", "dbf", "dbf_doc", "naive", "gated", "dms")  # the tables' row order
