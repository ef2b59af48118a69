"""Robustness campaigns: thousands of closed loops on robots that are not quite the model, on Dask.
:mod:`.spec` reads a campaign spec, :mod:`.draws` draws each run's inputs from its own seed,
:mod:`.store` keeps the folder (checked ``spec.json``, chunks, quarantine), :mod:`.runner` runs the
chunks in this process or on Dask and resumes, and :mod:`.summary` summarises and draws them.
"""

from .draws import draw_run, rerun
from .runner import (
    PROMISE_CHECK_RATE,
    SCHEDULER_TIMEOUT_S,
    certificate_columns,
    check_scheduler,
    run_campaign,
    run_chunk,
)
from .spec import PARAM_NAMES, STATE_NAMES, CampaignSpec
from .store import CAMPAIGN_FORMAT, load_results, read_campaign_folder
from .summary import campaign_figures, summarize, summarize_certificate

__all__ = [
    "CampaignSpec",
    "run_campaign",
    "run_chunk",
    "draw_run",
    "load_results",
    "summarize",
    "rerun",
    "read_campaign_folder",
    "check_scheduler",
    "certificate_columns",
    "summarize_certificate",
    "campaign_figures",
    "PARAM_NAMES",
    "STATE_NAMES",
    "CAMPAIGN_FORMAT",
    "PROMISE_CHECK_RATE",
    "SCHEDULER_TIMEOUT_S",
]
