# Paper-scale stand-in for the Anti-UAV RGB-T release: the real split sizes (160/67/91), visible
# 1920x1080 and infrared 640x512, hundreds of frames per sequence, the release's attribute prevalences
# where the study reports them (TC 60 %, FM 38 %, LI 37 %). Hours of CPU time: use num_workers.
name: paper
splits: {train: 160, val: 67, test: 91}
n_frames: [300, 600]
visible: {width: 1920, height: 1080, hfov_deg: 30.0}
infrared: {width: 640, height: 512, hfov_deg: 24.0, offset_deg: [0.4, 1.0], offset_jitter_deg: 0.2}
target: {size_px: [30.0, 250.0], min_size_px: 4.0}
motion: {waypoint_gap: [15, 50]}
attributes:
  {tc: 0.6, fm: 0.38, li: 0.37, sv: 0.3, lr: 0.2, tc_contrast: {easy: 0.5, mid: 0.25, hard: 0.1}}
presence: {shared: 0.75, ov_share: 0.35, oc_share: 0.1}
scene: {bird_size_px: [4.0, 12.0]}
