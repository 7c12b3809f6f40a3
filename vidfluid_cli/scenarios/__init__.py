"""Validation scenarios: hand-built inputs and experiment drivers (PySPH's ``examples/`` role).

Not used by the pipeline. The tests and benchmarks run them; they may use everything the
product has (config, store, stages), and they build their solver settings the way the simulate
stage does, from a :class:`~vidfluid_cli.config.SimulateConfig` through
:func:`vidfluid_cli.stages.simulate.solver_params`, so that what they measure is what users run.

Modules: :mod:`.volumes` (hand-written VOLUME.h5 scenes: dam break, hydrostatic tank),
:mod:`.tank` (a tank of still water with solids, for the rigid coupling), :mod:`.tracking`
(SPH with and without correction against exact wave frames).
"""
