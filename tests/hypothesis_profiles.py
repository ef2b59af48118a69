"""Hypothesis profiles: ``ci`` (default, sized for ``make test``) and ``long`` (``HYPOTHESIS_PROFILE=long``).

``ci`` is derandomized and keeps no example database, so the same commit gives the same
answer on every run (the examples Hypothesis once found are ``@example`` on their property).
``long`` draws new examples on every run, 20 times as many (``make test-slow``, or a search
with ``--hypothesis-seed=N``), and keeps what it finds under the system's temporary folder,
never in the working tree.
"""

import os
import tempfile

from hypothesis import HealthCheck, settings
from hypothesis.database import DirectoryBasedExampleDatabase

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
SCALE = {"ci": 1, "long": 20}
if PROFILE not in SCALE:
    raise RuntimeError(f"HYPOTHESIS_PROFILE must be one of {sorted(SCALE)}, got {PROFILE!r}")

_COMMON = dict(
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile("ci", derandomize=True, database=None, **_COMMON)
settings.register_profile(
    "long",
    derandomize=False,
    database=DirectoryBasedExampleDatabase(os.path.join(tempfile.gettempdir(), "omnilpv-hypothesis")),
    **_COMMON,
)
settings.load_profile(PROFILE)


def examples(n: int) -> int:
    """``n`` examples under the ``ci`` profile, scaled up under ``long``."""
    return n * SCALE[PROFILE]
