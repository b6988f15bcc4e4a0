"""The run's report: ``report.txt`` and the plots.

- :mod:`tracker.report.report` — :class:`StageReport` per stage (time, figures,
  notes, warnings), :func:`timed_stage`, :func:`render_report`;
- :mod:`tracker.report.warnings` — one function per stage of
  :mod:`tracker.pipeline.process` filling its stage report from the stage's
  result (the sentences come from :mod:`tracker.stages.validate` and
  :mod:`tracker.stages.damage`);
- :mod:`tracker.report.plots` — trajectories and ankle angles as PNG.

Nothing here knows how the run is scheduled.
"""

from tracker.report import warnings
from tracker.report.plots import (
    VIEWS,
    import_matplotlib,
    plot_angles,
    plot_trajectories,
    render_angles,
    render_trajectories,
)
from tracker.report.report import Report, StageReport, format_figure, render_report, timed_stage, write_report

__all__ = [
    "Report",
    "StageReport",
    "timed_stage",
    "render_report",
    "write_report",
    "format_figure",
    "warnings",
    "render_trajectories",
    "render_angles",
    "plot_trajectories",
    "plot_angles",
    "import_matplotlib",
    "VIEWS",
]
