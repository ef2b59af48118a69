"""numba's on-disk cache keys a compiled function on its own source file only.
The kernels here inline functions of other modules (the detector, the plant and controller of
:mod:`omnilpv.sim.kernels`); after an edit of one of those, numba would load the stale machine
code. :func:`drop_stale` removes this module's cached kernels when a dependency is newer, before
the first call compiles or loads them.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path


def drop_stale(module_file: str, dependencies: Iterable[str]) -> None:
    """Delete ``module_file``'s numba cache files older than the newest of ``dependencies``."""
    try:
        newest = max(Path(d).stat().st_mtime for d in [module_file, *dependencies])
    except (OSError, ValueError):
        return
    cache = Path(module_file).parent / "__pycache__"
    for path in cache.glob(f"{Path(module_file).stem}.*.nb[ic]"):
        try:
            if path.stat().st_mtime < newest:
                path.unlink()
        except OSError:  # another process removed or rewrote it meanwhile: numba copes
            pass
