# Unit-test preset: 2/1/1 sequences of 12 frames, visible 96x64, infrared 80x64; generates in well
# under a second. Deltas against uavfuse.data.synth.config.SynthConfig.
name: tiny
splits: {train: 2, val: 1, test: 1}
n_frames: [12, 12]
visible: {width: 96, height: 64, hfov_deg: 40.0}
infrared: {width: 80, height: 64}
target: {size_px: [5.0, 10.0]}
motion: {waypoint_gap: [3, 6]}
attributes: {fm_speed: 0.06}
presence: {shared: 0.75}
scene: {clouds: [0, 2], birds: [0, 1]}
