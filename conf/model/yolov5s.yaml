# YOLOv5s v7.0, the study's detector: the schema's defaults (uavfuse.config.ModelConfig).
