"""One self-contained HTML report of any output folder of omnilpv (works offline, nothing beside it).

>>> from omnilpv.report import write_report
>>> write_report("results/")                      # doctest: +SKIP
PosixPath('results/report.html')
"""

from .assemble import REPORT_NAME, build_report, report_path, write_report
from .decimate import minmax_indices

__all__ = ["build_report", "write_report", "report_path", "REPORT_NAME", "minmax_indices"]
