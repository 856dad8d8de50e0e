"""Whether a scene's particles fit in this machine's memory: a check of the machine, not of the
scene file (Simulation() makes it, parse_scene does not)."""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

from tsim.sim.scene.parse import _round_up_2sig
from tsim.sim.scene.schema import SceneError, water_particles

if TYPE_CHECKING:
    from tsim.sim.scene.schema import Scene


# memory of one fluid particle over a run, bytes: peak RSS per particle measured by
# benchmarks/step.py at 1M particles was 1588 (solver arrays, neighbour list, contact slots)
_BYTES_PER_PARTICLE = 1600


def _available_memory() -> int | None:
    """Available physical memory in bytes (falls back to total); None if unknown."""
    try:
        page = os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None
    for name in ("SC_AVPHYS_PAGES", "SC_PHYS_PAGES"):
        try:
            pages = os.sysconf(name)
        except (ValueError, OSError):
            continue
        if page > 0 and pages > 0:
            return page * pages
    return None


def check_fits_in_memory(scene: Scene) -> None:
    """SceneError (naming fluid.spacing and the spacing that would fit) if the scene's water holds
    more particles than this machine's available memory takes. Not part of parsing: a scene is
    valid or not whatever machine reads it (a sweep's scenes are checked where they are written,
    and run where the workers are); the solver asks this before it allocates anything."""
    label = str(scene.source) if scene.source is not None else "<scene>"
    s = scene.fluid.spacing
    volume, count = water_particles(scene)
    available = _available_memory()
    needed = count * _BYTES_PER_PARTICLE
    if available is not None and needed > available:
        fit = _round_up_2sig((volume * math.sqrt(2.0) * _BYTES_PER_PARTICLE / available) ** (1 / 3))
        raise SceneError(
            f"{label}: fluid.spacing = {s!r}: expected a spacing whose particles fit in memory: "
            f"{volume:.3g} m^3 of water gives about {count:.3g} particles needing "
            f"~{needed / 2**30:.3g} GiB, but only {available / 2**30:.3g} GiB is available; use a "
            f"spacing >= {fit:.2g} m"
        )
