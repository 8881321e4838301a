"""``run_batch(sim, duration, include_initial=True, fields=SAMPLE_FIELDS)``: the older
name of ``Simulation.run``, which the pipeline and the benches import."""

from .simulation import Simulation

run_batch = Simulation.run
