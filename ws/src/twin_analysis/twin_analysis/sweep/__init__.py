"""``twin sweep``: parameter studies and Monte Carlo robustness over in-process runs.

The data path, one module each:

* :mod:`.spec`: the validated sweep spec (``SweepSpec``) and its expansion into cases with
  stable ids and seeds (pure);
* :mod:`.cases`: one case = override params file + :func:`twin_bringup.inprocess.run_inprocess`
  + :func:`twin_analysis.metrics.joint_metrics` -> one row (pure apart from a temp dir);
* :mod:`.runner`: execution on Dask (local cluster or a scheduler address), retries,
  resume from ``DIR/cases/<case_id>.json``, progress, and ``bench_sweep``;
* :mod:`.table`: rows -> the results table and the paired controller comparison;
* :mod:`.plots`: metric vs parameter, robustness summary.
"""
