"""The domain's faces, one table for every layer: the name a scene file uses, the number the contact
records and the kernels use, the axis the face is normal to and the side of the domain it bounds.

The box [lo, hi] has five wall faces (the top is always open); an [[inflow]] enters through one of
the four sides. The scene (`[domain] walls`, `[[inflow]] face`), the fluid's wall terms and
constraints (sim.sph.boundary numbers them as WallFace), the world, the inflow, Bullet's wall
boxes and the walls' heatmap all read them from here.
"""

from dataclasses import dataclass
from enum import IntEnum


class WallFace(IntEnum):
    """The wall faces, as the contact records number them (FACES in this order)."""

    X_MINUS = 0
    X_PLUS = 1
    Y_MINUS = 2
    Y_PLUS = 3
    FLOOR = 4


@dataclass(frozen=True)
class Face:
    """One face of the domain's box."""

    number: WallFace
    name: str  # as the scene file names it
    axis: int  # the axis it is normal to: 0 x, 1 y, 2 z
    lower: bool  # whether it bounds the domain from below on that axis (at lo; else at hi)
    in_plane: tuple[int, int]  # the two axes (u, v) that span it

    @property
    def inward(self) -> float:
        """The sign of its inward normal (towards the water) on its axis."""
        return 1.0 if self.lower else -1.0


FACES = (
    Face(WallFace.X_MINUS, "x-", 0, True, (1, 2)),
    Face(WallFace.X_PLUS, "x+", 0, False, (1, 2)),
    Face(WallFace.Y_MINUS, "y-", 1, True, (0, 2)),
    Face(WallFace.Y_PLUS, "y+", 1, False, (0, 2)),
    Face(WallFace.FLOOR, "floor", 2, True, (0, 1)),
)
WALL_FACES = tuple(f.name for f in FACES)  # the wall faces' names, in the solver's face order
SIDE_FACES = WALL_FACES[:4]  # the faces an [[inflow]] may enter through
FACE = {f.name: f for f in FACES}  # name -> Face
