# Tiny-target preset of the CPU demo (DESIGN.md §8): YOLOv5n widths, heads on P3/P4 only, anchors refit
# by k-means to the training boxes (YOLOv5's defaults are far too large for 6-30 px drone boxes).
# Schema: uavfuse.config.ModelConfig. For tests / CI smoke runs set width_multiple: 0.125.
name: yolov5n-p34
width_multiple: 0.25
levels: [3, 4]            # P3/8 and P4/16 only: small drones need no P5
anchors: auto             # k-means on the training boxes (default anchors are far too large)
