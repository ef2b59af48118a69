"""Hypothesis profiles: ``ci`` (default, sized for ``make test``) and ``long`` (``HYPOTHESIS_PROFILE=long``).

Each property test asks for ``examples(n)``: ``n`` examples under ``ci``, 20 times as many
under ``long`` (a local run of a few minutes that reaches the rare branches).
"""

import os

from hypothesis import HealthCheck, settings

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
SCALE = {"ci": 1, "long": 20}
if PROFILE not in SCALE:
    raise RuntimeError(f"HYPOTHESIS_PROFILE must be one of {sorted(SCALE)}, got {PROFILE!r}")

for _name in SCALE:
    settings.register_profile(
        _name,
        deadline=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )
settings.load_profile(PROFILE)


def examples(n: int) -> int:
    """``n`` examples under the ``ci`` profile, scaled up under ``long``."""
    return n * SCALE[PROFILE]
