# CPU demo (what the main job trains on): 30/8/8 sequences of 40-60 frames, visible 384x216 (16:9),
# infrared 320x256 (5:4), drones 10-32 visible px (GT boxes about 6-30 x 3-20 px), TC in ~20 % of sequences. The values are the
# defaults of uavfuse.data.synth.config.SynthConfig; this file states only the name.
name: default
