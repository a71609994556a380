"""The hypothesis profiles of the test suite (a pytest plugin, loaded by ``conftest.py``).

Hypothesis runs under the ``ci`` profile unless ``HYPOTHESIS_PROFILE`` (or
``--hypothesis-profile``) names another: a fixed seed (``HYPOTHESIS_SEED``, so two runs
try the same examples), no deadline (a shared machine's pauses are not failures), the
reproduction blob printed with a failure (``@reproduce_failure``), and a database under
``.hypothesis/examples`` at the repository root that keeps every failing example, replayed
first by the next run.  ``HYPOTHESIS_PROFILE=dev`` explores with a fresh seed each run,
with the same database.  ``--hypothesis-seed N`` picks another seed.

Kept apart from ``conftest.py`` (which imports coavoid) so that a test can load these
profiles alone in a subprocess (``-p hypothesis_profiles``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings
from hypothesis.database import DirectoryBasedExampleDatabase

ROOT = Path(__file__).resolve().parents[1]

HYPOTHESIS_DB = DirectoryBasedExampleDatabase(str(ROOT / ".hypothesis" / "examples"))
HYPOTHESIS_SEED = int(os.environ.get("HYPOTHESIS_SEED", "13"))
# Both profiles start from hypothesis's own "default" profile, not from whatever is loaded:
# where hypothesis sees a CI server (the CI environment variable) it loads its built-in "ci"
# profile, whose derandomize=True would otherwise be inherited and would ignore the seed.
_DEFAULT = settings.get_profile("default")
settings.register_profile("ci", parent=_DEFAULT, derandomize=False, deadline=None,
                          print_blob=True, database=HYPOTHESIS_DB)
settings.register_profile("dev", parent=_DEFAULT, derandomize=False, deadline=None,
                          print_blob=True, database=HYPOTHESIS_DB)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Under the ``ci`` profile, fix hypothesis's seed unless ``--hypothesis-seed`` is given
    (runs before hypothesis's own plugin reads the option)."""
    profile = config.getoption("hypothesis_profile", None) or settings.get_current_profile_name()
    if profile == "ci" and config.getoption("hypothesis_seed", None) is None:
        config.option.hypothesis_seed = str(HYPOTHESIS_SEED)
