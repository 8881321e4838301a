"""``run_batch``: the name the pipeline and the benches import for ``Simulation.run``.

``Simulation.run`` is the batch path: one call of the compiled closed loop
(simulation.closed_loop) over every physics step, whose outputs are the same
bits as ``advance_to_next_output`` called once per output.
"""

from __future__ import annotations

from .simulation import SAMPLE_FIELDS, Simulation


def run_batch(
    sim: Simulation, duration: float, include_initial: bool = True, fields=SAMPLE_FIELDS
) -> dict:
    """``sim.run(duration, include_initial, fields)``."""
    return sim.run(duration, include_initial, fields)
