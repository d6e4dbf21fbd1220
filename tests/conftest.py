import os
from pathlib import Path

import pytest
from datasets import cacti_available

# The CACTI videos of a local copy beside the repository (how this project's machines
# and CI hold them); users point COSUP_DATA at their own copy or fetch them.
_SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
if "COSUP_DATA" not in os.environ and (_SHARED / "cacti").is_dir():
    os.environ["COSUP_DATA"] = str(_SHARED)


@pytest.fixture(scope="session")
def cacti_dir() -> Path:
    """The folder of the CACTI benchmark videos (``scenes.data``); skips the test without them."""
    from scenes.data import data_path

    if not cacti_available():
        pytest.skip("the CACTI videos are neither in $COSUP_DATA/cacti nor fetched (optics-sim data fetch cacti)")
    return data_path("cacti:drop40").parent
