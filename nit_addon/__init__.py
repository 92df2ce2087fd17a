"""NIT core: neural identity transfer between human meshes on the anny/MakeHuman template.

torch + numpy + scipy only (no bpy, no anny at run time). The public surface:

- ``prior_transfer(pose, identity)``: rotation-only deformation transfer, no network.
- ``load_template()``: the shipped template assets.
- ``read_template_mesh`` / ``write_mesh``: OBJ and PLY that keep the vertex order.
"""

from .mesh_io import read_template_mesh, write_mesh
from .prior import prior_transfer
from .template import load_template

__all__ = ["load_template", "prior_transfer", "read_template_mesh", "write_mesh"]
__version__ = "0.1.0"
