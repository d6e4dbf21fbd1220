from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cacti"


@pytest.fixture(scope="session")
def cacti_dir() -> Path:
    """The shared benchmark videos (``../shared/data/cacti`` beside the repository)."""
    if not DATA.is_dir():
        pytest.skip(f"shared benchmark videos not found at {DATA}")
    return DATA
