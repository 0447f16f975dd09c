"""Batched evaluation: the configurations (Table I rows as data), the compiled rollout, the
loop over batches (Outbound once, the fork, every configuration's Return), the run directory,
cohorts and episode pools, metrics and Table I.

  configurations  Configuration rows, resolve(names), threshold sweeps
  runner          Engine, run, run_batch;  runner_config: RunnerConfig (the [runner] table)
  rollout         the compiled 0.5 s chunk step over all rows;  host_leg: host policies
  leg_tables      episode and decision table columns;  results: RunDir, manifest, Parquet
  sharding        rows over local devices;  episode_pool, cohort: which episodes run
  metrics         SR, AR, SPL, nDTW, McNemar;  table1: Table I of a run
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "configurations": ("BUILTIN", "PAPER_TABLE", "Configuration", "resolve", "with_thresholds"),
        "runner": ("Engine", "run", "run_batch", "run_outbound"),
        "runner_config": ("RunnerConfig",),
        "results": ("RunDir", "read_tables"),
        "episode_pool": ("episode_pool", "episodes_from_file"),
        "cohort": ("Cohort", "pilot_cohort", "pilot_select", "select_cohort", "selected_pool"),
        "metrics": ("leg_metrics", "mcnemar_exact", "return_given_outbound"),
        "table1": ("format_table", "table_one"),
        "sharding": ("RowPlacement",),
    },
)
