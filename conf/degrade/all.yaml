# Every corruption of uavfuse.degrade, at severities 1-4 (the robustness study's default).
defaults:
  - visible
  - infrared
  - both
