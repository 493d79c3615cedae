"""The ensemble engine (internal): many realisations of the bump protocol
in one call. Users call :func:`jaxdig.run`, :func:`jaxdig.peek` and
:func:`jaxdig.sweep`; these modules are what they run on, and may change.

The modules, in the order a run flows through them:

- :mod:`~jaxdig._engine.records`: a run's bump records as plain NumPy arrays.
- :mod:`~jaxdig._engine.program`: the compiled per-lane program of a scene
  (the bump state machine, device side).
- :mod:`~jaxdig._engine.strategies`: how lanes are laid out on the devices
  (``vmap``, ``map``, ``cores``, ``cores-vmap``), compiled and cached.
- :mod:`~jaxdig._engine.progress`: the progress bar, the run-time estimate,
  and the signals that stop a run between chunks.
- :mod:`~jaxdig._engine.driver`: the host loop over chunks (:class:`Engine`,
  :func:`drive`), checkpoints written; a run in this process (:func:`run_here`).
- :mod:`~jaxdig._engine.checkpoints`: checkpoints read back (:func:`peek_records`).
- :mod:`~jaxdig._engine.pool`: one task per realisation on worker processes
  or any executor, with a shared progress board and a clean stop.
- :mod:`~jaxdig._engine.api`: a run's argument checks and its records
  (:func:`run_records`); :func:`jaxdig.run` (:mod:`jaxdig.api`) makes the
  results dataset of them.
"""
