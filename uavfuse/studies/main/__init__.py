"""The main study (:mod:`uavfuse.studies.main.study`): the research study itself, trained and evaluated
end to end, and the other commands on its config (train, infer, bench, report)."""
