"""The cross-camera stages of a run: each a function from the cameras' results to its own result.

- :mod:`tracker.stages.naming` — :func:`~tracker.stages.naming.name_targets`:
  the same target gets the same name in every camera; options
  :class:`~tracker.stages.targets.NamingParams`;
- :mod:`tracker.stages.reidentify` — targets across occlusions, and which
  targets are the markers (what it shares with naming is in
  :mod:`tracker.stages.targets`);
- :mod:`tracker.stages.reconstruct` — :func:`~tracker.stages.reconstruct.reconstruct`:
  time matching, intersection, filtering → ``Points3D``;
- :mod:`tracker.stages.angles` — :func:`~tracker.stages.angles.compute_angles`:
  ankle angles (JCA) → ``AnglesResult``;
- :mod:`tracker.stages.validate` — leave-out validation of the calibration
  and the checks behind the report's warnings;
- :mod:`tracker.stages.evidence` — separate calibration videos paired with
  the right motion videos;
- :mod:`tracker.stages.damage` — damaged frames and the 3D samples built on them;
- :mod:`tracker.stages.lenses` — cameras calibrated through a lens file.

The package imports none of them: import the module of the stage you use,
so that a worker process (or a command's first checks) imports only what
its work needs.
"""

__all__: list[str] = []
