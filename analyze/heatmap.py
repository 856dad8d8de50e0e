"""Cumulative impulse per mesh face (heatmap.vtp) and its off-screen render (heatmap.png)."""

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyvista as pv

from tsim.record.reader import RecordedSurface, RunReader
from tsim.sim.faces import FACES, WALL_FACES  # the wall face numbers 0..4, as the solver logs them
from tsim.sim.state import BodyStates, ContactLog, SurfaceKind

_WALL_AXES = tuple(f.in_plane for f in FACES)  # the in-plane axes (u, v) of each wall face
_WALL_PLANE = tuple((f.axis, 0 if f.lower else 1) for f in FACES)  # (normal axis, 0: at lo / 1: at hi)
_MAX_TILES = 400  # along a wall's edge: keeps a large domain's wall heatmap small


class WallTiles:
    """The domain walls' five faces cut into square tiles, so the walls' heatmap shows where on
    a wall the water hit and not only which wall: a record goes to the tile under its point.
    Tile edge: the LP cell (the records are aggregated per cell), larger when a side would
    exceed _MAX_TILES tiles along an edge. Tile k of face f: base[f] + iu * nv[f] + iv."""

    def __init__(self, lo, hi, size: float, faces: tuple[str, ...] = WALL_FACES) -> None:
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        ext = self.hi - self.lo
        self.size = max(float(size), float(ext.max()) / _MAX_TILES)
        # an open face (not in `faces`) has no tiles
        self.shape = [
            tuple(max(1, int(np.ceil(ext[a] / self.size - 1e-9))) for a in ax) if name in faces else (0, 0)
            for ax, name in zip(_WALL_AXES, WALL_FACES, strict=True)
        ]
        self.base = np.cumsum([0] + [u * v for u, v in self.shape])
        self.n_tiles = int(self.base[-1])
        self.face = np.repeat(np.arange(5, dtype=np.int32), np.diff(self.base))  # face of each tile

    def tile(self, face: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Tile of each record on wall face `face` (0..4) at `point`."""
        out = np.empty(face.shape[0], dtype=np.int64)
        for f, (a, b) in enumerate(_WALL_AXES):
            m = face == f
            if not m.any():
                continue
            nu, nv = self.shape[f]
            iu = np.clip(((point[m, a] - self.lo[a]) / self.size).astype(np.int64), 0, nu - 1)
            iv = np.clip(((point[m, b] - self.lo[b]) / self.size).astype(np.int64), 0, nv - 1)
            out[m] = self.base[f] + iu * nv + iv
        return out

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices, quads) of every tile, in tile order."""
        verts, quads, nvert = [], [], 0
        for f, ((a, b), (n, side)) in enumerate(zip(_WALL_AXES, _WALL_PLANE, strict=True)):
            nu, nv = self.shape[f]
            if nu == 0:
                continue
            u = np.minimum(self.lo[a] + self.size * np.arange(nu + 1), self.hi[a])
            v = np.minimum(self.lo[b] + self.size * np.arange(nv + 1), self.hi[b])
            uu, vv = np.meshgrid(u, v, indexing="ij")
            p = np.empty((uu.size, 3))
            p[:, a], p[:, b] = uu.ravel(), vv.ravel()
            p[:, n] = self.hi[n] if side else self.lo[n]
            iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
            k = (iu * (nv + 1) + iv).ravel() + nvert
            quads.append(np.stack([k, k + nv + 1, k + nv + 2, k + 1], axis=1))
            verts.append(p)
            nvert += len(p)
        return np.vstack(verts), np.vstack(quads)


@dataclass
class HeatmapData:
    """What one surface's faces took over the analysed frames, one row per face (the walls: one
    per tile of a wall face, see WallTiles)."""

    surface: str
    surface_id: int
    impulse: np.ndarray  # (F,3) sum of the records' J, N s
    abs_impulse: np.ndarray  # (F,) sum of the records' |J|, N s
    peak: np.ndarray  # (F,) largest |sum of J| in one frame, N s
    count: np.ndarray  # (F,) int64 particle contacts (sum of the records' `count`)
    records: np.ndarray  # (F,) int64 impulse records
    face: np.ndarray  # (F,) int32 the surface's face number of each row (a mesh: 0..F-1)
    tiles: WallTiles | None = None  # the walls' tiling; None for a mesh

    @property
    def n_faces(self) -> int:
        return int(self.abs_impulse.shape[0])

    @property
    def cum_impulse(self) -> np.ndarray:
        """(F,) |sum of J|, N s: the cumulative impulse the heatmap shows."""
        return np.linalg.norm(self.impulse, axis=1)

    @property
    def total(self) -> np.ndarray:
        """(3,) the surface's total impulse, N s."""
        return self.impulse.sum(axis=0)


class HeatmapAccumulator:
    """Streams frames' ContactLogs into per-face sums (memory: a few arrays per mesh face).

    Records on a surface without a mesh here, or with a face number outside its mesh, are not
    placed; `unplaced` counts them per surface name, so that no impulse disappears silently."""

    def __init__(
        self,
        surfaces: tuple[RecordedSurface, ...],
        face_counts: Mapping[str, int],
        walls: WallTiles | None = None,
    ) -> None:
        self.data: dict[str, HeatmapData] = {}
        self._by_id: dict[int, HeatmapData] = {}
        for s in surfaces:
            tiles = walls if s.kind == SurfaceKind.WALLS else None
            if tiles is not None:
                f, face = tiles.n_tiles, tiles.face
            elif s.name in face_counts and s.kind != SurfaceKind.WALLS:
                f = int(face_counts[s.name])
                face = np.arange(f, dtype=np.int32)
            else:
                continue
            d = HeatmapData(
                s.name,
                s.id,
                np.zeros((f, 3)),
                np.zeros(f),
                np.zeros(f),
                np.zeros(f, dtype=np.int64),
                np.zeros(f, dtype=np.int64),
                face,
                tiles,
            )
            self.data[s.name] = d
            self._by_id[s.id] = d
        self._names = {s.id: s.name for s in surfaces}
        self.unplaced: dict[str, int] = {}

    @classmethod
    def for_reader(cls, reader: RunReader, meshes: Mapping | None = None) -> "HeatmapAccumulator":
        """Every mesh of the recording, and the walls tiled at the LP cell size."""
        meshes = reader.meshes() if meshes is None else meshes
        md = reader.metadata
        walls = None
        if any(s.kind == SurfaceKind.WALLS for s in reader.surfaces):
            walls = WallTiles(md.domain.min, md.domain.max, md.grid.cell, md.domain.wall_faces)
        return cls(reader.surfaces, {n: len(m.faces) for n, m in meshes.items()}, walls)

    def add(self, contacts: ContactLog) -> None:
        if not contacts.n:
            return
        order = np.argsort(contacts.surface, kind="stable")
        bounds = np.flatnonzero(np.diff(contacts.surface[order])) + 1
        for sel in np.split(order, bounds):
            s = int(contacts.surface[sel[0]])
            d = self._by_id.get(s)
            face = contacts.face[sel].astype(np.int64)
            nf = (len(WALL_FACES) if d.tiles is not None else d.n_faces) if d is not None else 0
            ok = (face >= 0) & (face < nf)
            if not ok.all():
                name = self._names.get(s, f"#{s}")
                self.unplaced[name] = self.unplaced.get(name, 0) + int((~ok).sum())
            if d is None or not ok.any():
                continue
            sel, face = sel[ok], face[ok]
            if d.tiles is not None:
                face = d.tiles.tile(face, contacts.point[sel])
            j = contacts.impulse[sel]
            np.add.at(d.impulse, face, j)
            np.add.at(d.abs_impulse, face, np.linalg.norm(j, axis=1))
            np.add.at(d.count, face, contacts.count[sel].astype(np.int64))
            np.add.at(d.records, face, 1)
            # a face can hold several records in one frame (one per LP cell): sum them first
            uf, inv = np.unique(face, return_inverse=True)
            fj = np.zeros((uf.size, 3))
            np.add.at(fj, inv, j)
            np.maximum.at(d.peak, uf, np.linalg.norm(fj, axis=1))

    def result(self) -> dict[str, HeatmapData]:
        return self.data


def accumulate_heatmap(reader: RunReader, frames: slice | None = None) -> dict[str, HeatmapData]:
    """Per surface name (every mesh surface, and the walls, tiled): the per-face cumulative
    impulse of the selected frames, streamed one frame at a time."""
    from tsim.analyze.summary import iter_frames

    acc = HeatmapAccumulator.for_reader(reader)
    for f in iter_frames(reader, frames):
        acc.add(f.contacts)
    return acc.result()


def body_poses(bodies: BodyStates) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Body name -> (position, quaternion x y z w) of its centre-of-mass frame."""
    return {n: (bodies.position[i], bodies.quaternion[i]) for i, n in enumerate(bodies.names)}


def _rotation(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def heatmap_mesh(
    meshes: Mapping,
    data: Mapping[str, HeatmapData],
    *,
    surfaces: tuple[RecordedSurface, ...],
    poses: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[pv.PolyData, list[str]]:
    """Every surface of `data` in world coordinates as one PolyData with cell data per face:
    cum_impulse |sum J|, abs_impulse sum |J|, impulse (sum J, vector), peak_impulse, count,
    records (N s, N s, N s, N s, -, -), impulse_per_area (cum_impulse over the face's area,
    N s/m^2), surface_id and face (the face's number on its surface; the walls come as their
    tiles, `face` 0..4 the wall face).

    Terrain and structures are recorded in world coordinates; a body's mesh is in its body frame
    and is placed at its pose in `poses` (the last analysed frame's). A body without a pose, and
    are left out; the second value lists what was left out, and why."""
    kinds = {s.name: s.kind for s in surfaces}
    pts, cells, arrays, skipped = (
        [],
        [],
        {
            k: []
            for k in (
                "cum_impulse",
                "abs_impulse",
                "impulse",
                "peak_impulse",
                "count",
                "records",
                "surface_id",
                "face",
            )
        },
        [],
    )
    base = 0
    for name, d in data.items():
        if d.tiles is not None:
            v, faces = d.tiles.mesh()
        else:
            m = meshes.get(name)
            if m is None:
                skipped.append(f"{name}: no mesh in the recording")
                continue
            v = np.asarray(m.vertices, dtype=float)
            faces = np.asarray(m.faces, dtype=np.int64)
            if kinds.get(name) == SurfaceKind.BODY:
                if poses is None or name not in poses:
                    skipped.append(f"{name}: no pose (a body is placed at its last pose)")
                    continue
                pos, quat = poses[name]
                v = v @ _rotation(quat).T + np.asarray(pos, dtype=float)
        if len(faces) != d.n_faces:
            skipped.append(f"{name}: {len(faces)} faces in the mesh, {d.n_faces} in the data")
            continue
        pts.append(v)
        faces = np.asarray(faces, dtype=np.int64)
        cells.append(np.hstack([np.full((len(faces), 1), faces.shape[1]), faces + base]).ravel())
        base += len(v)
        arrays["cum_impulse"].append(d.cum_impulse)
        arrays["abs_impulse"].append(d.abs_impulse)
        arrays["impulse"].append(d.impulse)
        arrays["peak_impulse"].append(d.peak)
        arrays["count"].append(d.count)
        arrays["records"].append(d.records)
        arrays["surface_id"].append(np.full(d.n_faces, d.surface_id, dtype=np.int32))
        arrays["face"].append(d.face.astype(np.int32))
    if not pts:
        return pv.PolyData(), skipped
    mesh = pv.PolyData(np.vstack(pts), faces=np.concatenate(cells))
    for k, parts in arrays.items():
        mesh.cell_data[k] = np.concatenate(parts)
    # per unit area: faces of every size (a terrain's large triangles, a building's small ones, the
    # wall tiles) become comparable, as pressure impulse (N s/m^2)
    area = np.asarray(mesh.compute_cell_sizes(length=False, area=True, volume=False).cell_data["Area"])
    mesh.cell_data["impulse_per_area"] = np.divide(
        mesh.cell_data["cum_impulse"], area, out=np.zeros_like(area), where=area > 0
    )
    return mesh, skipped


def _quiet_vtk_logger() -> None:
    import vtk

    # without a display VTK tries X first and logs a warning before it falls back to EGL/OSMesa
    if not os.environ.get("DISPLAY"):
        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)


def shown_heatmap(mesh: pv.PolyData, surfaces: tuple[RecordedSurface, ...] = ()) -> pv.PolyData:
    """What a render shows of `mesh`: not the two near walls (x-, y-), which would hide the scene.
    Where a terrain lies on the floor (a seabed at the floor's height) the two fight for the
    pixels; there the floor is drawn a hair below the terrain, and the terrain's faces on the
    floor plane that took nothing are left out, so that whichever of the two took the load shows."""
    walls = {s.id for s in surfaces if s.kind == SurfaceKind.WALLS}
    if not (walls and mesh.n_cells):
        return mesh
    sid, face = np.asarray(mesh.cell_data["surface_id"]), np.asarray(mesh.cell_data["face"])
    is_wall = np.isin(sid, list(walls))
    drop = is_wall & np.isin(face, (0, 2))
    terrain = [s.id for s in surfaces if s.kind == SurfaceKind.TERRAIN]
    floor = is_wall & (face == 4)
    if terrain and floor.any():
        z_floor = mesh.extract_cells(np.flatnonzero(floor)).bounds[4]
        tol = 1e-6 * max(mesh.length, 1e-12)
        centre_z = np.asarray(mesh.cell_centers().points[:, 2])  # a face on the plane: centre on it
        on_floor = np.isin(sid, terrain) & (np.abs(centre_z - z_floor) < tol)
        drop |= on_floor & ~(np.asarray(mesh.cell_data["cum_impulse"]) > 0)
    shown = mesh.extract_cells(np.flatnonzero(~drop)).extract_surface(algorithm="dataset_surface")
    if terrain and floor.any():
        # the floor's points a hair down (they are the floor's own: wall tiles share no points)
        fl = np.isin(shown.cell_data["surface_id"], list(walls)) & (shown.cell_data["face"] == 4)
        ids = np.unique(shown.extract_cells(np.flatnonzero(fl))["vtkOriginalPointIds"]) if fl.any() else []
        if len(ids):
            pts = shown.points.copy()
            pts[ids, 2] -= 1e-3 * mesh.length
            shown.points = pts
    return shown


DECADES = 3  # the colour scale's span below its top: what is 1000 times weaker shows as none


def heatmap_range(meshes) -> tuple[float, float] | None:
    """The log colour range (N s/m^2) of impulse_per_area in `meshes`: from the 99.9th percentile
    of the faces that took any (a single hot face must not wash the others out) down DECADES
    decades; None when no face took anything."""
    pos = [np.asarray(m.cell_data["impulse_per_area"], dtype=float) for m in meshes if m.n_cells]
    pos = np.concatenate(pos) if pos else np.zeros(0)
    pos = pos[pos > 0]
    if not pos.size:
        return None
    hi = float(np.percentile(pos, 99.9))
    lo = max(float(pos.min()), hi * 10.0**-DECADES)
    return (lo / 10, hi * 10) if hi <= lo else (lo, hi)


def add_heatmap(
    pl: pv.Plotter,
    mesh: pv.PolyData,
    *,
    surfaces: tuple[RecordedSurface, ...] = (),
    clim: tuple[float, float] | None = None,
    scalar_bar: bool = True,
) -> None:
    """Draw `mesh` (from heatmap_mesh) on `pl`: impulse_per_area on a log scale in `clim` (default
    heatmap_range of this mesh; values past it take its end colours), faces that took nothing in
    grey, the domain box outlined."""
    shown = shown_heatmap(mesh, surfaces)
    if not shown.n_cells:
        return
    clim = clim if clim is not None else heatmap_range([shown])
    if clim is None:
        pl.add_mesh(shown, color="lightgrey")
        pl.add_text("no impulse recorded", position="lower_left", color="black", font_size=12)
    else:
        j = np.asarray(shown.cell_data["impulse_per_area"], dtype=float)
        shown.cell_data["J"] = np.where(j > 0, j, np.nan)  # log scale: the untouched faces are NaN
        pl.add_mesh(
            shown,
            scalars="J",
            preference="cell",
            log_scale=True,
            clim=clim,
            cmap="inferno",
            nan_color="lightgrey",
            show_edges=False,
            show_scalar_bar=scalar_bar,
            # mostly ambient light: the colour stays readable on faces seen at a slant
            ambient=0.45,
            diffuse=0.55,
            specular=0.0,
            scalar_bar_args={
                "title": "cumulative impulse per area, |sum J| / A (N s/m^2)",
                "color": "black",
                "vertical": False,
                "fmt": "%.2e",
                "n_labels": 5,
                "position_x": 0.25,
                "position_y": 0.04,
                "width": 0.5,
                "height": 0.06,
                "title_font_size": 22,
                "label_font_size": 18,
            },
        )
    pl.add_mesh(pv.Box(mesh.bounds).outline(), color="black", line_width=1)


def oblique_view(pl: pv.Plotter, bounds=None) -> None:
    """The heatmaps' camera: obliquely from above the -x -y side, on `bounds` (xmin, xmax, ymin,
    ymax, zmin, zmax; default everything drawn)."""
    pl.view_vector((-1.0, -1.6, 1.1), viewup=(0.0, 0.0, 1.0))
    if bounds is not None:
        pl.reset_camera(bounds=tuple(float(b) for b in bounds))
    pl.camera.zoom(1.1)


def structure_bounds(mesh: pv.PolyData, surfaces: tuple[RecordedSurface, ...], margin: float = 0.15):
    """The bounds of the structures and bodies in `mesh`, grown by `margin` of their size on each
    side; None when there are none."""
    ids = [s.id for s in surfaces if s.kind in (SurfaceKind.STRUCTURE, SurfaceKind.BODY)]
    if not ids or not mesh.n_cells:
        return None
    sel = np.flatnonzero(np.isin(mesh.cell_data["surface_id"], ids))
    if not sel.size:
        return None
    b = np.asarray(mesh.extract_cells(sel).bounds, dtype=float).reshape(3, 2)
    grow = margin * (b[:, 1] - b[:, 0]).max()
    b[:, 0] -= grow
    b[:, 1] += grow
    return b.ravel()


def _heatmap_image(
    mesh: pv.PolyData,
    surfaces: tuple[RecordedSurface, ...],
    title: str,
    window_size: tuple[int, int],
    clim,
    bounds,
) -> np.ndarray:
    """One off-screen heatmap render (add_heatmap, oblique_view) as an RGB(A) image array."""
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        pl.set_background("white")
        add_heatmap(pl, mesh, surfaces=surfaces, clim=clim)
        if title:
            pl.add_text(title, position="upper_left", color="black", font_size=12)
        oblique_view(pl, bounds)
        return pl.screenshot(return_img=True)
    finally:
        pl.close()


def render_heatmap(
    mesh: pv.PolyData,
    path: str | Path,
    *,
    surfaces: tuple[RecordedSurface, ...] = (),
    title: str = "",
    window_size: tuple[int, int] = (1600, 1000),
    clim: tuple[float, float] | None = None,
) -> Path:
    """heatmap.png: `mesh` (from heatmap_mesh) off screen, coloured by impulse_per_area on a log
    scale (faces that took nothing in grey; `clim` in N s/m^2, default this mesh's
    heatmap_range), seen obliquely from above the -x -y side.

    Of the walls only the far sides (x+, y+) and, unless there is a terrain, the floor are drawn
    (see shown_heatmap); the domain box is outlined."""
    return render_heatmaps([(mesh, surfaces, title)], path, window_size=window_size, clim=clim)


def render_heatmaps(
    panels,
    path: str | Path,
    *,
    window_size: tuple[int, int] = (1400, 1000),
    bounds=None,
    clim: tuple[float, float] | None = None,
) -> Path:
    """Several heatmaps side by side in one PNG, on one colour scale (`clim`, default
    heatmap_range over all of them) and one camera (on `bounds`, default everything): `panels`
    is a sequence of (mesh from heatmap_mesh, surfaces, title)."""
    from matplotlib.image import imsave

    _quiet_vtk_logger()
    path = Path(path)
    if clim is None:
        clim = heatmap_range([shown_heatmap(m, s) for m, s, _ in panels])
    images = [_heatmap_image(m, s, title, window_size, clim, bounds) for m, s, title in panels]
    imsave(path, np.concatenate(images, axis=1))
    return path
