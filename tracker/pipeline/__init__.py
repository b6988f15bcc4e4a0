"""The commands' pipelines: from a command's arguments to the output folder.

- :mod:`tracker.pipeline.inputs` — every option and user file read and
  checked before any worker starts (light: a mistake is one line at once);
- :mod:`tracker.pipeline.commands` — ``process``, ``track``, ``demo``,
  ``batch``: arguments → inputs checked → workers started → pipeline;
- :mod:`tracker.pipeline.options` — :class:`~tracker.pipeline.options.ProcessOptions`,
  one frozen options object per run holding each stage's own;
- :mod:`tracker.pipeline.pool` — the run's worker pool (how many, what they preload);
- :mod:`tracker.pipeline.cameras` — every camera's scan, identification
  and tracking as one job each on the pool;
- :mod:`tracker.pipeline.process` — ``cine3d process``: the stages in order
  (:func:`~tracker.pipeline.process.run_process`);
- :mod:`tracker.pipeline.track` — ``cine3d track``: one camera alone;
- :mod:`tracker.pipeline.demo` — ``cine3d demo``: render a trial and process it;
- :mod:`tracker.pipeline.outputs` — a run's results written into the trial folder.

The package imports none of them: every command imports
:mod:`~tracker.pipeline.commands` first, which must stay light so that a
mistake in the inputs is reported before anything heavy is imported.
"""

__all__: list[str] = []
