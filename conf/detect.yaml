# uavfuse detect — run a trained study on an RGB + thermal video pair (schema: uavfuse.config.DetectConfig).
#   uavfuse detect visible=rgb.mp4 infrared=ir.mp4                 # the default study's detectors, seed 0
#   uavfuse detect sequence=data/synth/default/test/seq_000 out=outputs/detect/seq_000
#   uavfuse detect infrared=ir.mp4 study=smoke seed=1 video=false   # one stream (ir), timing only
#   uavfuse detect visible=a.mp4 infrared=b.mp4 weights.visible=rgb.pt weights.infrared=ir.pt theta_cls=0.5
defaults:
  - detect_schema
  - _self_
