"""VTK XML files for ParaView (appended binary, LZ4 blocks): particles, contacts, colour field, PVD series."""

from collections.abc import Iterable, Mapping
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pyvista as pv
import vtk
from vtk.util import numpy_support

from tsim.sim.state import ColourField, ContactLog, FluidState

# one writer per dataset type; XML formats only, since ParaView's PVD reader wants XML files
_WRITERS = {
    "vtkPolyData": (vtk.vtkXMLPolyDataWriter, ".vtp"),
    "vtkImageData": (vtk.vtkXMLImageDataWriter, ".vti"),
    "vtkUnstructuredGrid": (vtk.vtkXMLUnstructuredGridWriter, ".vtu"),
}


def write_vtk(data: vtk.vtkDataObject, path: str | Path) -> Path:
    """Write `data` as a VTK XML file in appended binary (no base64), LZ4-compressed blocks.

    pyvista's save(binary=True) writes inline base64 of zlib blocks: for 100k particles 136 ms
    against 7 ms here (a 3.4M-node colour field: 93 ms against 4 ms), so the VTK writers are
    driven directly. LZ4 rather than none or zlib: analysing the coast sample's 51 frames wrote
    161 MB in 4.1 s uncompressed, 116 MB in 3.4 s with LZ4 (less to write), 85 MB in 6.9 s with
    zlib. ParaView reads LZ4 blocks since 5.5."""
    path = Path(path)
    try:
        cls, ext = _WRITERS[data.GetClassName()]
    except KeyError:
        raise TypeError(f"no VTK XML writer for {data.GetClassName()}") from None
    if path.suffix != ext:
        raise ValueError(f"{path}: a {data.GetClassName()} is written as {ext}")
    w = cls()
    w.SetFileName(str(path))
    w.SetInputData(data)
    w.SetDataModeToAppended()
    w.EncodeAppendedDataOff()
    w.SetCompressorTypeToLZ4()
    w.SetHeaderTypeToUInt64()  # block sizes above 4 GiB stay readable
    if not w.Write():
        raise OSError(f"cannot write {path}")
    return path


def _vtk_array(a: np.ndarray, name: str) -> vtk.vtkDataArray:
    # deep copies: a shallow VTK array does not keep its numpy buffer alive once in a dataset
    arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(a), deep=True)
    arr.SetName(name)
    return arr


def point_cloud(points: np.ndarray, point_data: Mapping[str, np.ndarray]) -> pv.PolyData:
    """Points with one vertex cell each (ParaView draws no cell-less point) and their arrays;
    built with VTK directly, since pyvista refuses empty arrays (a frame without contacts)."""
    n = int(points.shape[0])
    pd = vtk.vtkPolyData()
    p = vtk.vtkPoints()
    p.SetData(_vtk_array(points.reshape(n, 3), "Points"))
    pd.SetPoints(p)
    verts = vtk.vtkCellArray()
    verts.SetData(
        _vtk_array(np.arange(n + 1, dtype=np.int64), "offsets"),
        _vtk_array(np.arange(n, dtype=np.int64), "connectivity"),
    )
    pd.SetVerts(verts)
    for name, a in point_data.items():
        pd.GetPointData().AddArray(_vtk_array(a, name))
    return pv.wrap(pd)


def particles_polydata(fluid: FluidState) -> pv.PolyData:
    """The fluid particles with every field: velocity (vector), speed, rho, p, id. float32: the
    recording's own precision (id int64)."""
    v = fluid.v.astype(np.float32)
    return point_cloud(
        fluid.x.astype(np.float32),
        {
            "velocity": v,
            "speed": np.linalg.norm(v, axis=1),
            "rho": fluid.rho.astype(np.float32),
            "p": fluid.p.astype(np.float32),
            "id": fluid.ids.astype(np.int64),
        },
    )


def contacts_polydata(contacts: ContactLog, surface_names: Mapping[int, str] | None = None) -> pv.PolyData:
    """A frame's impulse records as points: impulse (vector, N s), impulse_magnitude |J|, normal,
    surface_id, face, t, count; the surface table as field data `surface_names` (entry i: the
    name of surface id i)."""
    c = contacts
    pd = point_cloud(
        c.point.astype(np.float64),
        {
            "impulse": c.impulse.astype(np.float64),
            "impulse_magnitude": np.linalg.norm(c.impulse, axis=1),
            "normal": c.normal.astype(np.float32),
            "surface_id": c.surface.astype(np.int32),
            "face": c.face.astype(np.int32),
            "t": c.t.astype(np.float64),
            "count": c.count.astype(np.int32),
        },
    )
    if surface_names:
        names = vtk.vtkStringArray()
        names.SetName("surface_names")
        table = [""] * (max(surface_names) + 1)
        for i, n in surface_names.items():
            table[i] = n
        for n in table:
            names.InsertNextValue(n)
        pd.GetFieldData().AddArray(names)
    return pd


def colour_image(colour: ColourField) -> pv.ImageData:
    """The smoothed colour field on the LP grid's nodes as image data (point data `colour`)."""
    img = pv.ImageData(
        dimensions=colour.values.shape,
        spacing=(colour.spacing,) * 3,
        origin=tuple(float(c) for c in colour.origin),
    )
    # VTK's point order has x fastest: Fortran order of values[a, b, c]
    img.point_data["colour"] = np.ravel(colour.values, order="F").astype(np.float32, copy=False)
    return img


def write_pvd(path: str | Path, entries: Iterable[tuple[float, str]]) -> Path:
    """A ParaView collection: (time, file relative to the .pvd's folder) per step, times written
    with repr() so that they read back as the exact floats."""
    path = Path(path)
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    lines += [
        f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(f)}/>' for t, f in entries
    ]
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.write_text("\n".join(lines))
    return path
