"""NIT's core: neural identity transfer between human meshes on the anny / MakeHuman template.

The front door. The Blender operators and panel, ``nit_batch.py``, ``nit_demo.py`` and the CLI
use only the names below; the modules behind them are free to change. Bodies are (13718, 3) arrays
in metres in the template's vertex order, or (19158, 3) MakeHuman / MPFB base meshes.

Transfers:
- ``transfer(pose, identity, *, method="network", finetune_steps=None, refine=True, ...)``
- ``transfer_sequence(poses, identity, *, finetune="identity", refine=False, ...)`` -> (T, V, 3)
- ``iter_transfer_sequence(...)``: the same as ``Frames`` and ``Progress`` events
- ``prior_transfer(pose, identity)``: rotation-only deformation transfer, no network
- ``morph(pose, identity_a, identity_b, weights)``: bodies between two identities
- ``to_identity_mesh(result, identity)``: a result on a MakeHuman identity's 19,158 vertices

Any other mesh topology: ``transfer(..., pose_faces=F, identity_faces=G)`` (and the sequences)
register it once a process; ``register(vertices, faces)`` -> ``Registration`` (``.save(path)``,
``load_registration(path)``, ``.residual_mm``), ``registration_for(vertices, faces)`` (cached).

Inputs and files: ``body`` (a checked body, so that nothing checks it twice), ``read_mesh``,
``read_template_mesh``, ``write_mesh``, ``write_pc2``, ``atomic_path``, ``load_template``,
``load_samples``. Weights: ``load_model``, ``save_model``, ``new_model``, ``model_card``.
Errors: ``TopologyError``, ``UnitsError``, ``WeightsError``, ``AssetError`` (all ValueError).
Constants: ``nit_addon.defaults``, re-exported here.

Importing this package needs nothing beyond the standard library; numpy is imported on first use of
a function, torch on first use of the network, and nothing here ever imports bpy, anny, matplotlib
or tqdm (the offline tools are in ``nit_addon.lab``).
"""

from .defaults import (
    ACCEPTED_COUNTS_TEXT,
    ACCEPTED_VERTEX_COUNTS,
    DEFAULT_FINETUNE_MODE,
    DEFAULT_FINETUNE_STEPS,
    DEFAULT_GROUND,
    DEFAULT_METHOD,
    FINETUNE_MODES,
    GROUNDS,
    METHODS,
    N_BASE_MESH_VERTICES,
    N_TEMPLATE_VERTICES,
    NETWORK_REQUIREMENTS,
    NUMPY_REQUIREMENT,
    REFINE_DESCRIPTION,
    REFINE_SEQUENCE,
    REFINE_TRANSFER,
    SHAPE_KEY_FRAME_LIMIT,
    TRANSFER_FINETUNE_STEPS,
)

__version__ = "0.1.0"

# public name -> the module behind the door that defines it, imported on first use
_LAZY = {
    "transfer": "api",
    "transfer_sequence": "api",
    "iter_transfer_sequence": "api",
    "prior_transfer": "api",
    "morph": "api",
    "to_identity_mesh": "api",
    "registration_for": "api",
    "most_standing": "api",
    "register": "registration",
    "Registration": "registration",
    "RegistrationError": "registration",
    "load_registration": "registration",
    "topology_key": "registration",
    "Frames": "events",
    "Progress": "events",
    "body": "validate",
    "Body": "validate",
    "TopologyError": "validate",
    "UnitsError": "validate",
    "load_model": "weights",
    "save_model": "weights",
    "new_model": "weights",
    "model_card": "weights",
    "WeightsError": "weights",
    "WEIGHTS_PATH": "weights",
    "read_mesh": "mesh_io",
    "read_template_mesh": "mesh_io",
    "write_mesh": "mesh_io",
    "write_like": "mesh_io",
    "write_pc2": "mesh_io",
    "PC2Writer": "mesh_io",
    "atomic_path": "files",
    "cannot_write_in": "files",
    "load_template": "template",
    "AssetError": "template",
    "load_samples": "samples",
}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # the next lookup is a plain attribute
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])


__all__ = [
    "ACCEPTED_COUNTS_TEXT",
    "ACCEPTED_VERTEX_COUNTS",
    "AssetError",
    "Body",
    "DEFAULT_FINETUNE_MODE",
    "DEFAULT_FINETUNE_STEPS",
    "DEFAULT_GROUND",
    "DEFAULT_METHOD",
    "FINETUNE_MODES",
    "GROUNDS",
    "Frames",
    "METHODS",
    "N_BASE_MESH_VERTICES",
    "N_TEMPLATE_VERTICES",
    "NETWORK_REQUIREMENTS",
    "PC2Writer",
    "NUMPY_REQUIREMENT",
    "Progress",
    "REFINE_DESCRIPTION",
    "REFINE_SEQUENCE",
    "REFINE_TRANSFER",
    "SHAPE_KEY_FRAME_LIMIT",
    "TRANSFER_FINETUNE_STEPS",
    "TopologyError",
    "UnitsError",
    "WEIGHTS_PATH",
    "WeightsError",
    "atomic_path",
    "body",
    "cannot_write_in",
    "iter_transfer_sequence",
    "load_model",
    "load_samples",
    "load_template",
    "model_card",
    "morph",
    "most_standing",
    "new_model",
    "prior_transfer",
    "read_mesh",
    "read_template_mesh",
    "register",
    "registration_for",
    "Registration",
    "RegistrationError",
    "load_registration",
    "topology_key",
    "save_model",
    "to_identity_mesh",
    "transfer",
    "transfer_sequence",
    "write_like",
    "write_mesh",
    "write_pc2",
]
