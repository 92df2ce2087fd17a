"""NIT core: neural identity transfer between human meshes on the anny/MakeHuman template.

torch + numpy + scipy only (no bpy, no anny at run time). The public surface, (13718, 3) float32
arrays in metres in the template's vertex order:

- ``load_model(path=None)``: the network, the shipped weights by default.
- ``transfer(pose, identity, *, finetune_steps=None, model=None)``: one transfer (50 fine-tune steps by
  default, 0 for feed-forward).
- ``transfer_sequence(poses, identity, *, finetune="identity", model=None)``: a (T, 13718, 3) clip.
- ``prior_transfer(pose, identity)``: rotation-only deformation transfer, no network.
- ``load_template()``, ``read_template_mesh``, ``write_mesh``.
"""

from .api import load_model, transfer, transfer_sequence
from .mesh_io import read_template_mesh, write_mesh
from .prior import prior_transfer
from .template import load_template

__all__ = ["load_model", "load_template", "prior_transfer", "read_template_mesh", "transfer",
           "transfer_sequence", "write_mesh"]  # fmt: skip
__version__ = "0.1.0"
