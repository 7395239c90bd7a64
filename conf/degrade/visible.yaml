# The RGB camera's corruptions (uavfuse.degrade): compose with others, e.g. degrade=[visible,infrared].
corruptions:
  visible: [low_light, haze, motion_blur, noise, occlusion, dropout]
