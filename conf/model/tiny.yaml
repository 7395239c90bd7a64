# Tiny-target preset of the CPU demo (DESIGN.md §8): YOLOv5n widths, heads on P3/P4 only, anchors refit
# by k-means to the training boxes (YOLOv5's defaults are far too large for 6-30 px drone boxes).
# Schema: uavfuse.study.training.ModelConfig. For tests / CI smoke runs set width_multiple: 0.125.
name: yolov5n-p34
depth_multiple: 0.33
width_multiple: 0.25
num_classes: 1
levels: [3, 4]
anchors: auto
anchors_per_level: 3
evidence_activation: relu
init_from: null
conf_thres: 0.25
