# CPU demo (what the main job trains on): 40/12/60 sequences of 30-50 frames, visible 384x216 (16:9,
# 27° wide: 1.5x the thermal camera's angular resolution), infrared 320x256 (5:4, 34°), drones 15-48
# visible px (about as many pixels in both streams), TC / LI / LR / OC in 20 % of the sequences of every
# split (stratified: a 60-sequence test split has 12 of each). The values are the defaults of
# uavfuse.data.synth.config.SynthConfig; this file states only the name.
name: default
