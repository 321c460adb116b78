"""Campaigns: independent jobs on local worker processes or a Dask cluster, results merged.

:mod:`.engine` runs the jobs (:func:`run_campaign`); :mod:`.report` writes their merged
report (:func:`write_report`). See :mod:`wbqp.campaign.engine` for the engines, their
start method and what happens when a job or a worker fails.
"""

from .engine import CampaignInfo, CampaignResults, Job, run_campaign
from .report import Column, versions, write_report

__all__ = [
    "CampaignInfo",
    "CampaignResults",
    "Column",
    "Job",
    "run_campaign",
    "versions",
    "write_report",
]
