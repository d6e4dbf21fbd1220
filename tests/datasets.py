"""Which benchmark datasets are at hand for the tests (``$COSUP_DATA`` or the user cache)."""


def cacti_available() -> bool:
    """Whether the CACTI benchmark videos are at hand (``$COSUP_DATA/cacti`` or fetched)."""
    from scenes.data import verify

    return all(state.startswith("ok") for state in verify("cacti").values())
