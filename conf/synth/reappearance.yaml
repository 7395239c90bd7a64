# The detect-track study's absence–reappearance data (`make run EXP=detect_track`): the CPU demo's cameras,
# scenes and drones, but every sequence carries one long occlusion (40 % of its 50-70 frames, in both
# cameras), so a detector must lose the target and find it again. Only val (calibration) and test are
# used; deltas against uavfuse.data.synth.config.SynthConfig.
name: reappearance
splits: {train: 1, val: 4, test: 8}
n_frames: [50, 70]
presence: {visible: 0.6, infrared: 0.6, oc_share: 1.0, ov_share: 0.0}
