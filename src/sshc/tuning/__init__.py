"""Sweeps of controller settings and tuning for an objective (``sshc sweep``, ``sshc tune``).

:mod:`~sshc.tuning.spec` reads a sweep spec and lays out its design, :mod:`~sshc.tuning.cells`
makes the content-addressed cells and runs one, :mod:`~sshc.tuning.store` keeps their results
(Parquet), :mod:`~sshc.tuning.drivers` runs cells serially or on Dask,
:mod:`~sshc.tuning.measures` and :mod:`~sshc.tuning.pareto` summarise them, and
:mod:`~sshc.tuning.search` tunes. Nothing here imports Dask or pyarrow until a sweep runs.
"""

__all__: list[str] = []
