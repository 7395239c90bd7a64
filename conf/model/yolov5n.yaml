# YOLOv5n v7.0 (schema: uavfuse.study.training.ModelConfig).
name: yolov5n
depth_multiple: 0.33
width_multiple: 0.25
num_classes: 1
levels: [3, 4, 5]
anchors: default
anchors_per_level: 3
evidence_activation: relu
init_from: null
conf_thres: 0.25
