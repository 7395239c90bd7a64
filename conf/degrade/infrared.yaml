# The thermal camera's corruptions (uavfuse.degrade).
corruptions:
  infrared: [crossover, noise, blur, decoys, dropout]
