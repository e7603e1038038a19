"""Scripted test campaigns: sweeps and Monte-Carlo runs, scored and summarised.

``spec`` reads campaign files, ``metrics`` scores a run, ``execute`` runs jobs
(local processes, Dask, live targets, numpy batches), ``runner`` keeps the
record and writes the results, ``report`` the HTML page.
"""

from .spec import Campaign, CampaignError, load_campaign, parse_campaign, shipped_campaigns

__all__ = ["Campaign", "CampaignError", "load_campaign", "parse_campaign", "shipped_campaigns"]
