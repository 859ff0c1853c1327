"""The reference sweep the sweep tests compare against."""

import pytest

from .fakes import sweep_with_fakes


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """An uninterrupted 100-run sweep of the fake design, in this process."""
    return sweep_with_fakes(tmp_path_factory.mktemp("reference"))
