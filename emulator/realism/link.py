"""The field profile's rover link: its loss and latency through the `[faults]` link mechanism.

SPEC §5.6 asks for the same mechanism as ``link_loss`` / ``link_latency_s``
of SPEC §5.5, so the field profile does not build its own: it folds its
figures into the link's fault spec — independent losses combine as
1 − (1 − a)(1 − b), latencies add.
"""

from __future__ import annotations

from dataclasses import replace

from emulator.faults.schedule import FaultSpec
from emulator.realism.spec import RealismSpec


def link_faults(faults: FaultSpec, realism: RealismSpec) -> FaultSpec:
    """The fault spec the rover link runs with: the scenario's faults and the field's link."""
    if realism.link_loss == 0.0 and realism.link_latency_s == 0.0:
        return faults
    loss = 1.0 - (1.0 - faults.link_loss) * (1.0 - realism.link_loss)
    return replace(
        faults, link_loss=loss, link_latency_s=faults.link_latency_s + realism.link_latency_s
    )
