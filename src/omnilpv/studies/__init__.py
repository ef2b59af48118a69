"""Studies built on designs and runs: experiments from files, robustness campaigns, the saturation study."""

from .campaign import CampaignSpec, rerun, run_campaign
from .experiment import Experiment, trajectory_from_dict
from .saturation_study import saturation_study

__all__ = ["Experiment", "trajectory_from_dict", "CampaignSpec", "run_campaign", "rerun", "saturation_study"]
