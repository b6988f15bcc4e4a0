"""cine3d's pixel side: from videos to the output folder, layer by layer.

Each package's ``__init__`` lists its own API; this one re-exports nothing,
so that importing one module (a camera's worker, the command line's first
checks) pays for that module alone.

- :mod:`tracker.errors`, :mod:`tracker.video`, :mod:`tracker.corrections`,
  :mod:`tracker.artefacts` — errors, reading videos, a person's
  corrections, the typed values the stages hand each other;
- :mod:`tracker.lights`, :mod:`tracker.blobs`, :mod:`tracker.identify`,
  :mod:`tracker.tracking` — one camera's pixels: timing lights, blobs,
  control points, 2D tracks; :mod:`tracker.render` draws synthetic trials;
- :mod:`tracker.formats`, :mod:`tracker.trial` — the files and the output folder;
- :mod:`tracker.scan`, :mod:`tracker.camera` — one camera's GO2: scan a
  video, then identify and track on the scan; :mod:`tracker.parallel` —
  the worker pool, which knows nothing of cameras;
- :mod:`tracker.stages` — the cross-camera stages (naming, reconstruction,
  angles, validation);
- :mod:`tracker.report` — ``report.txt`` and the plots;
- :mod:`tracker.pipeline` — the commands' pipelines; :mod:`tracker.review`,
  :mod:`tracker.batch` — the review page and batches;
- :mod:`tracker.cli` — the ``cine3d`` command.

The pure math is the :mod:`solver` package.
"""
