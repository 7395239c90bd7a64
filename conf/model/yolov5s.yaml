# YOLOv5s v7.0, the study's detector (schema: uavfuse.study.training.ModelConfig).
name: yolov5s
depth_multiple: 0.33
width_multiple: 0.50
num_classes: 1
levels: [3, 4, 5]        # P3/8, P4/16, P5/32
anchors: default         # default (YOLOv5's) | auto (k-means on the training boxes) | [[[w, h], ...], ...] pixels
anchors_per_level: 3
evidence_activation: relu  # relu (the study) | softplus
init_from: null          # optional official YOLOv5 state_dict file (weights_only), e.g. COCO yolov5s
conf_thres: 0.25         # post-processing threshold of the selected detection (validation, records)
