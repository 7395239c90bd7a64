# Corruptions of the pair (uavfuse.degrade): the streams out of sync, and simultaneous dropouts.
corruptions:
  both: [offset, dropout]
