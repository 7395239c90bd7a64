# The CPU: the schema's defaults (uavfuse.config.TrainerConfig); never part of an artifact key.
