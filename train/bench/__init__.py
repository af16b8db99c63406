"""``masenv bench``: every controller on every seed, common random numbers, as tasks.

A benchmark run is a list of independent tasks, so the same code serves the serial
bench and any distributed executor (a Ray sweep runs exactly these tasks)::

    tasks = planning.plan(cfg)                  # list[BenchTask]: validated, ordered
    results = [execute.run_task(t) for t in tasks]  # TaskResult each: pure
    doc = merge.merge(cfg, results)             # the results.json document
    report.write(doc, merge.figure_traces(results), cfg.out)  # atomic directory

The modules, bottom first:

* :mod:`~train.bench.settings`: :class:`~train.bench.settings.BenchConfig` (checked
  when built), the seed grammar, :class:`~train.bench.settings.BenchError`.
* :mod:`~train.bench.scoring`: the bench's scenario (one plant step per env step,
  the bench's horizon and jitter) and the per-seed, per-agent metrics of a rollout.
  Multi-sine leaders: each component is fitted; the per-component lags and
  amplitude ratios are reported as ``phase_lag_deg@<omega>`` /
  ``amplitude_ratio@<omega>`` and ``phase_lag_deg`` is the lag at the dominant
  (largest-amplitude) component.
* :mod:`~train.bench.bundles`: the learned rows, the shipped policies, loading a
  bundle before any simulation and once per process.
* :mod:`~train.bench.tasks`: :class:`~train.bench.tasks.BenchTask` (frozen,
  serialisable, with a stable ``task_id``, the key of a results store) and
  :class:`~train.bench.tasks.TaskResult`.
* :mod:`~train.bench.planning`: every check (scenario, controllers, ``--set``
  options, bundles, window, memory) and the split of the seeds into chunks of
  ``cfg.chunk_size``: one task per (controller, chunk).
* :mod:`~train.bench.execute`: one task as one batch of
  :class:`masenv.simulator.core.BatchedCore` (env b seeded with ``seeds[b]``,
  bit-identical to a single env with that seed, so the per-seed results do not
  depend on the chunk size; memory is bounded by the chunk); the trajectory of the
  first seed is kept by the first chunk only (the figures need no more).
* :mod:`~train.bench.merge`: the document from results in any order (duplicates,
  unknown and missing tasks are refused) and the paper-claim numbers.
* :mod:`~train.bench.decompose`: the error decomposition (privileged oracle rows,
  kept out of the fair comparison).
* :mod:`~train.bench.report`: ``results.json`` (nested
  ``controllers.<name>.agents.<agent>.<metric> = {mean, std, per_seed}``),
  ``results.md`` (the table and the paper-claim lines), ``results.csv`` (long
  format) and PNG figures, written atomically.
* :mod:`~train.bench.pipeline`: all of it in this process; :mod:`~train.bench.golden`
  the regression run; :mod:`~train.bench.cli` the command's options.

Common random numbers: every random quantity (disturbances, measurement noise, link
delays, initial conditions) is drawn from the env's own generator at reset or from
its counter-based stream, independently of the actions, so every controller sees
the same realisations for the same seed.
"""
