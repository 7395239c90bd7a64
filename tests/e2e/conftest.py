"""The end-to-end files' main job: by default a copy of the session's shared smoke study for the file
alone (``tests/smoke_study.py``), the console script working on it. A file that only reads the study, or
that runs another study, defines its own ``main_job``."""

import pytest
from smoke_study import in_study, smoke_study_copy


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    with in_study(smoke_study_copy(tmp_path_factory)) as root:
        yield root
