"""The mesh room: meshio meshes and files to G-maps and back, time series, generators.

:mod:`~gmrules.engine.mesh.build` turns cells into a G-map (α2/α3 gluing, manifold checks),
:mod:`~gmrules.engine.mesh.write` turns a G-map back into meshio cells, single files and
time series, :mod:`~gmrules.engine.mesh.generators` builds grids, boxes and polylines, and
:mod:`~gmrules.engine.mesh.jba` reads and writes
Jerboa's JBA G-maps, and :func:`load_mesh` takes either a generator spec or a file.  It
imports the G-map room only.

Example:
    >>> from gmrules.engine.mesh import load_mesh
    >>> load_mesh("grid:4x3:tri").count_cells("face")
    24
"""

from gmrules.engine.mesh.build import MeshBuild, build_gmap, from_cells, from_meshio, read_mesh
from gmrules.engine.mesh.generators import box, from_spec, grid, is_spec, polyline
from gmrules.engine.mesh.jba import read_jba, write_jba
from gmrules.engine.mesh.load import load_mesh
from gmrules.engine.mesh.write import TimeSeriesWriter, to_meshio, write_mesh

__all__ = ["MeshBuild", "TimeSeriesWriter", "box", "build_gmap", "from_cells", "from_meshio",
           "from_spec", "grid", "is_spec", "load_mesh", "polyline", "read_jba", "read_mesh",
           "to_meshio", "write_jba", "write_mesh"]
