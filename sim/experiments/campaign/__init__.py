"""Campaigns: Monte Carlo and parameter studies of many seeded cases, flown on Dask, results in Parquet.

``spec`` reads and expands campaign files, ``engine`` flies the cases on a Dask cluster, ``store`` writes the
Parquet datasets, ``report`` writes report.md and its figures.
"""

from sim.experiments.campaign.spec import CampaignError, CampaignPlan, Case, load_campaign, parse_campaign

__all__ = ["CampaignError", "CampaignPlan", "Case", "load_campaign", "parse_campaign"]
