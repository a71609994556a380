"""Campaigns: thousands of seeded randomized scenarios under several controllers, run on a
process pool or a Dask cluster, stored as Parquet parts, summarized with confidence
intervals (``coavoid campaign``, ``coavoid summarize``; ``docs/campaigns.md``)."""
