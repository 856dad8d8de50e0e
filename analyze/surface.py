"""The free surface: the colour field's iso-surface (VTK flying edges), in world coordinates."""

import numpy as np
import pyvista as pv
import vtk
from vtk.util import numpy_support

from tsim.sim.state import ColourField


def free_surface(colour: ColourField | None, *, iso: float = 0.5, normals: bool = True) -> pv.PolyData:
    """Triangles where the colour field crosses `iso` (0.5: half way between fluid and air), with
    point normals when `normals`; empty when there is no field or it never crosses `iso`.

    vtkFlyingEdges3D rather than skimage.measure.marching_cubes: the same triangles, 3x faster
    on a 3.3M-node field (13 ms against 42 ms here, benchmarks/analyze.py's machine). Where the
    fluid touches the grid's edge (the floor, a wall) the surface stays open: no water-air
    interface is there."""
    if colour is None or colour.values.size == 0 or min(colour.values.shape) < 2:
        return pv.PolyData()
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
