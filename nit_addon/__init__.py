"""NIT core: neural identity transfer between human meshes on the anny/MakeHuman template.

torch + numpy + scipy only (no bpy, no anny at run time). The rotation prior, the template and mesh
I/O need numpy alone: torch is imported on first use of the network, so that ``import nit_addon``
and ``prior_transfer`` work where torch is not installed. The public surface, (13718, 3) float32
arrays in metres in the template's vertex order:

- ``load_model(path=None)``: the network, the shipped weights by default.
- ``transfer(pose, identity, *, finetune_steps=None, model=None, refine=True)``: one transfer (50
  fine-tune steps by default, 0 for none; refined by the consensus of four answers unless
  ``refine=False``, see ``nit_addon.refine``).
- ``transfer_sequence(poses, identity, *, finetune="identity", model=None, refine=False)``: a
  (T, 13718, 3) clip.
- ``prior_transfer(pose, identity)``: rotation-only deformation transfer, no network.
- ``load_template()``, ``read_template_mesh``, ``write_mesh``.
"""

from .prior import prior_transfer
from .template import load_template

_LAZY = {
    "load_model": "api",
    "transfer": "api",
    "transfer_sequence": "api",
    "read_template_mesh": "mesh_io",
    "write_mesh": "mesh_io",
}


def __getattr__(name: str):
    import importlib
    from pathlib import Path

    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    if (Path(__file__).parent / f"{name}.py").is_file():  # a submodule, such as nit_addon.api
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "load_model",
    "load_template",
    "prior_transfer",
    "read_template_mesh",
    "transfer",
    "transfer_sequence",
    "write_mesh",
]
__version__ = "0.1.0"
