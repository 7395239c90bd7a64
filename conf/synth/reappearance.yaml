# The detect-track study's absence–reappearance data (`make run EXP=detect_track`): the CPU demo's cameras,
# scenes and drones, but every sequence carries one long occlusion (40 % of its 50-70 frames, in both
# cameras), so a detector must lose the target and find it again. Only val (calibration) and test are
# used: 30 sequences each, so the switching thresholds come from at least 30 started tracks (one per
# sequence at least) and each contrast is resampled over 30 sequences; deltas against
# uavfuse.data.synth.config.SynthConfig.
name: reappearance
splits: {train: 1, val: 30, test: 30}
n_frames: [50, 70]
presence: {visible: 0.6, infrared: 0.6, oc_share: 1.0, ov_share: 0.0}
