"""Monte Carlo campaigns: many seeded fast-mode landings from one campaign file (SPEC §5.4).

One module per job, joined only by the small types of ``campaign_file`` and
``variants``: ``campaign_file`` reads and validates the TOML, ``variants``
expands it into runs, ``execution`` flies them on dask.distributed,
``result_store`` keeps one record per finished run (so a killed campaign
resumes), ``statistics`` and ``plots`` turn the records into the table,
``summary.json`` and figures, and ``command`` is the ``emulator campaign`` CLI.
"""
