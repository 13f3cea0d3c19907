"""The application layer: what the CLI and the REST API both do, with typed inputs and
domain errors (:mod:`app.services.errors`).

* :mod:`~app.services.documents` -- the schemas of stored documents (battery, power model,
  vehicle), safe JSON loading and the one NaN policy;
* :mod:`~app.services.missions` -- missions from uploaded bytes;
* :mod:`~app.services.evaluation` -- the go/no-go report;
* :mod:`~app.services.batteries` -- battery fits from cycler tests;
* :mod:`~app.services.power_models` -- power-model training from flight logs;
* :mod:`~app.services.vehicles` -- built-in profiles, composing and rescaling a vehicle;
* :mod:`~app.services.replay` -- the mission ahead for a replay;
* :mod:`~app.services.files` -- atomic output files.

pydantic lives here and never in :mod:`app.core` (tests/core/test_purity.py).
Import the submodules directly; this package imports nothing, so a command pays only for
what it uses.
"""
