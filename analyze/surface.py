"""The free surface: the colour field's iso-surface, in world coordinates.

Two extractors of the same triangles: VTK's flying edges (vtkFlyingEdges3D, the default) and
scikit-image's marching cubes (Lewiner et al. 2003; `tsim analyze --surface skimage`, with
scikit-image installed: `pip install "tsim[skimage]"`). `python benchmarks/surface.py` times both
on the same field; the faster is the default.
"""

import numpy as np
import pyvista as pv
import vtk
from vtk.util import numpy_support

from tsim.sim.state import ColourField

METHODS = ("vtk", "skimage")  # the iso-surface extractors, the default first


class SurfaceMethodError(ValueError):
    """The extractor asked for is not installed or not known."""


def check_method(method: str) -> None:
    """SurfaceMethodError unless `method` is an extractor that can run here (scikit-image
    installed for "skimage")."""
    if method not in METHODS:
        raise SurfaceMethodError(f"surface method {method!r}: expected one of {', '.join(METHODS)}")
    if method == "skimage":
        try:
            import skimage.measure  # noqa: F401
        except ImportError:
            raise SurfaceMethodError(
                'surface method "skimage" needs scikit-image: pip install "tsim[skimage]"'
            ) from None


def free_surface(
    colour: ColourField | None, *, iso: float = 0.5, normals: bool = True, method: str = "vtk"
) -> pv.PolyData:
    """Triangles where the colour field crosses `iso` (0.5: half way between fluid and air), with
    point normals when `normals`; empty when there is no field or it never crosses `iso`.
    `method`: "vtk" (flying edges) or "skimage" (marching cubes), the same triangles (module
    docstring). Where the fluid touches the grid's edge (the floor, a wall) the surface stays
    open: no water-air interface is there."""
    check_method(method)
    if colour is None or colour.values.size == 0 or min(colour.values.shape) < 2:
        return pv.PolyData()
    if method == "skimage":
        return _marching_cubes(colour, iso, normals)
    img = vtk.vtkImageData()
    img.SetDimensions(*colour.values.shape)
    img.SetSpacing(colour.spacing, colour.spacing, colour.spacing)
    img.SetOrigin(*(float(c) for c in colour.origin))
    # x fastest in VTK's point order: Fortran order of values[a, b, c]; keep `flat` alive until Update
    flat = np.ravel(colour.values, order="F").astype(np.float32, copy=False)
    arr = numpy_support.numpy_to_vtk(flat, deep=False)
    arr.SetName("colour")
    img.GetPointData().SetScalars(arr)
    fe = vtk.vtkFlyingEdges3D()
    fe.SetInputData(img)
    fe.SetValue(0, iso)
    fe.SetComputeNormals(normals)
    fe.SetComputeGradients(False)
    fe.SetComputeScalars(False)  # every value would be `iso`
    fe.Update()
    out = pv.wrap(fe.GetOutput())
    return out if out.n_points else pv.PolyData()


def _marching_cubes(colour: ColourField, iso: float, normals: bool) -> pv.PolyData:
    """scikit-image's marching cubes of the field, as a PolyData in world coordinates."""
    from skimage import measure

    values = np.asarray(colour.values, dtype=np.float32)
    if not (values.min() < iso < values.max()):
        return pv.PolyData()
    verts, faces, _, _ = measure.marching_cubes(values, level=iso, spacing=(colour.spacing,) * 3)
    if faces.shape[0] == 0:
        return pv.PolyData()
    verts = verts.astype(np.float64) + np.asarray(colour.origin, dtype=np.float64)
    # skimage's triangles wind with their normals into the higher values (the water): reversed,
    # they face the air, as VTK's normals do
    tris = faces[:, [0, 2, 1]].astype(np.int64)
    cells = np.hstack([np.full((tris.shape[0], 1), 3, dtype=np.int64), tris])
    out = pv.PolyData(verts, cells.ravel())
    if normals:
        out = out.compute_normals(cell_normals=False, point_normals=True, auto_orient_normals=False)
    return out
