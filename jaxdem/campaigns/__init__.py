"""Campaigns: a scenario's design run on an engine in batches into a resumable netCDF store.

- :mod:`jaxdem.campaigns.run`: :func:`~jaxdem.campaigns.run.run_campaign` (scenario x design x engine),
  :func:`~jaxdem.campaigns.run.simulate` (one batch, no store), :func:`~jaxdem.campaigns.run.run_batches`
  (any ``simulate(batch, progress)`` callable), :func:`~jaxdem.campaigns.run.run_repose_campaign`.
- :mod:`jaxdem.campaigns.engines`: :data:`~jaxdem.campaigns.engines.ENGINES` (``"jaxdem"``).
- :mod:`jaxdem.campaigns.design`: reading designs; :mod:`jaxdem.campaigns.store`: the store, its identity
  and errors; :mod:`jaxdem.campaigns.dask`: batches on Dask; :mod:`jaxdem.campaigns.compile_cache`: JAX's
  persistent compilation cache.
"""
