# YOLOv5n v7.0: YOLOv5s with a quarter of the widths (deltas on uavfuse.config.ModelConfig).
name: yolov5n
width_multiple: 0.25
