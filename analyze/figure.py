"""overview.png, the paper's Fig. 2: one frame's free surface and impulses on the 3D scene, beside
the run's impulse histogram."""

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyvista as pv

from tsim.analyze.heatmap import _quiet_vtk_logger, _rotation, body_poses, oblique_view
from tsim.analyze.histogram import ImpulseHistogram
from tsim.record.reader import RecordedSurface
from tsim.sim.state import ContactLog, SurfaceKind


class FramePicker:
    """Keeps the one frame the overview shows: `index` if given, else the frame in which the
    structures and bodies took the largest impulse (the sum over them of each one's |sum J|; the
    terrain's, then the walls', when none of those is hit): the moment the water strikes the
    town. Holds one frame's surface and contacts at a time."""

    def __init__(self, surfaces: tuple[RecordedSurface, ...], index: int | None = None) -> None:
        self.index = index
        kind = {s.id: s.kind for s in surfaces}
        self._rank = np.zeros(max(kind, default=-1) + 1, dtype=np.int64)  # 0 walls, 1 terrain, 2 the rest
        for i, k in kind.items():
            self._rank[i] = 0 if k == SurfaceKind.WALLS else 1 if k == SurfaceKind.TERRAIN else 2
        self.best: tuple | None = None  # (score, frame index, time, free surface, contacts, bodies)

    def _score(self, c: ContactLog) -> tuple[float, float, float]:
        """Per rank (the rest, terrain, walls): the sum over its surfaces of |sum J| in the frame."""
        if not c.n:
            return 0.0, 0.0, 0.0
        net = np.zeros((self._rank.size, 3))
        np.add.at(net, c.surface, c.impulse)
        per_rank = np.bincount(self._rank, weights=np.linalg.norm(net, axis=1), minlength=3)
        return float(per_rank[2]), float(per_rank[1]), float(per_rank[0])

    def add(self, frame, surface: pv.PolyData) -> None:
        if self.index is not None:
            if frame.index == self.index:
                self.best = ((0.0, 0.0, 0.0), frame.index, frame.time, surface, frame.contacts, frame.bodies)
            return
        score = self._score(frame.contacts)
        if self.best is None or score > self.best[0]:
            self.best = (score, frame.index, frame.time, surface, frame.contacts, frame.bodies)


def scene_meshes(meshes: Mapping, surfaces: tuple[RecordedSurface, ...], bodies) -> pv.PolyData:
    """Terrain, structures and bodies (at their poses in `bodies`) as one PolyData, world frame."""
    poses = body_poses(bodies) if bodies is not None else {}
    parts = []
    for s in surfaces:
        m = meshes.get(s.name)
        if m is None or s.kind == SurfaceKind.WALLS:
            continue
        v = np.asarray(m.vertices, dtype=float)
        if s.kind == SurfaceKind.BODY:
            if s.name not in poses:
                continue
            pos, quat = poses[s.name]
            v = v @ _rotation(quat).T + np.asarray(pos, dtype=float)
        f = np.asarray(m.faces, dtype=np.int64)
        parts.append(pv.PolyData(v, np.column_stack([np.full(len(f), 3), f]).ravel()))
    return pv.merge(parts) if parts else pv.PolyData()


def _trim(img: np.ndarray, margin: int = 12) -> np.ndarray:
    """The image cropped to what is not background white, plus a margin."""
    ink = (
        np.flatnonzero((img[..., :3] < 250).any(axis=2).any(axis=0)),
        np.flatnonzero((img[..., :3] < 250).any(axis=2).any(axis=1)),
    )
    if not ink[0].size:
        return img
    (x0, x1), (y0, y1) = (ink[0][[0, -1]]), (ink[1][[0, -1]])
    return img[max(y0 - margin, 0) : y1 + margin + 1, max(x0 - margin, 0) : x1 + margin + 1]


def render_overview(
    path: str | Path,
    *,
    picker: FramePicker,
    meshes: Mapping,
    surfaces: tuple[RecordedSurface, ...],
    histogram: ImpulseHistogram,
    domain: tuple | None = None,
    title: str = "",
    window_size: tuple[int, int] = (1500, 1100),
) -> Path | None:
    """overview.png: left, the picked frame's free surface (translucent blue) over the terrain,
    structures and bodies (grey) with that frame's impulse records on them as points coloured by
    |J| (log scale, the walls' records left out); right, the histogram of every analysed record.
    None when the picker holds no frame (the requested one was not analysed)."""
    if picker.best is None:
        return None
    from matplotlib.figure import Figure

    _quiet_vtk_logger()
    path = Path(path)
    _, index, t, fsurf, contacts, bodies = picker.best
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        pl.set_background("white")
        solids = scene_meshes(meshes, surfaces, bodies)
        if solids.n_cells:
            pl.add_mesh(solids, color="#c8c8c8", ambient=0.35, diffuse=0.65, specular=0.0)
        if fsurf is not None and fsurf.n_cells:
            pl.add_mesh(fsurf, color="#3a7bd5", opacity=0.45, smooth_shading=True, specular=0.3)
        walls = [s.id for s in surfaces if s.kind == SurfaceKind.WALLS]
        if contacts.n:
            keep = ~np.isin(contacts.surface, walls)
            if not keep.any():  # only the walls were hit: show them rather than nothing
                keep[:] = True
            j = np.linalg.norm(contacts.impulse[keep], axis=1)
            pts = pv.PolyData(np.asarray(contacts.point[keep], dtype=float))
            pts.point_data["|J| (N s)"] = np.maximum(j, 1e-30)
            hi = float(j.max()) if j.size else 1.0
            lo = max(float(j[j > 0].min()) if (j > 0).any() else hi, hi * 1e-4)
            pl.add_mesh(
                pts,
                scalars="|J| (N s)",
                log_scale=True,
                clim=(lo, max(hi, lo * 10)),
                cmap="inferno",
                render_points_as_spheres=True,
                point_size=7,
                scalar_bar_args={
                    "title": "impulse record |J| (N s)",
                    "color": "black",
                    "fmt": "%.1e",
                    "vertical": False,
                    "position_x": 0.25,
                    "position_y": 0.04,
                    "width": 0.5,
                    "height": 0.05,
                    "title_font_size": 20,
                    "label_font_size": 16,
                },
            )
        if domain is not None:
            pl.add_mesh(
                pv.Box(
                    bounds=(
                        domain[0][0],
                        domain[1][0],
                        domain[0][1],
                        domain[1][1],
                        domain[0][2],
                        domain[1][2],
                    )
                ).outline(),
                color="black",
                line_width=1,
            )
        oblique_view(pl)
        img = _trim(pl.screenshot(return_img=True))
    finally:
        pl.close()
    fig = Figure(figsize=(16, 6.4), dpi=110)
    ax3d, axh = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.45, 1.0]})
    ax3d.imshow(img)
    ax3d.set_axis_off()
    ax3d.set_title(
        f"frame {index}, t = {t:.3g} s: free surface and that frame's impulse records", fontsize=10
    )
    histogram.draw(axh, title="every impulse record of the run, by magnitude")
    if title:
        fig.suptitle(title, fontsize=12)
    fig.tight_layout()
    fig.savefig(path)
    return path
