"""The names every front end shows or accepts, in one place: the vertex counts NIT reads, the
methods and fine-tune modes with their labels, and the defaults. Plain Python, so that Blender's
panel can draw them before numpy or torch is importable."""

from __future__ import annotations

N_TEMPLATE_VERTICES = 13718  # the anny / NIT template, in anny's vertex order
N_BASE_MESH_VERTICES = 19158  # the MakeHuman / MPFB base mesh, helpers included
ACCEPTED_VERTEX_COUNTS = (N_TEMPLATE_VERTICES, N_BASE_MESH_VERTICES)
ACCEPTED_COUNTS_TEXT = (
    f"{N_TEMPLATE_VERTICES:,} (the NIT / anny template) or {N_BASE_MESH_VERTICES:,} "
    "(the MakeHuman / MPFB base mesh)"
)

# method name -> (label, description)
METHODS = {
    "network": (
        "Neural (NIT)",
        "The trained network on the geometric prior, with test-time fine-tuning",
    ),
    "prior": (
        "Geometric prior",
        "Rotation-only deformation transfer: no network, no weights file",
    ),
}
DEFAULT_METHOD = "network"

# where a result stands up and down: ground name -> (label, description)
GROUNDS = {
    "contact": (
        "Feet on the Floor",
        "The result's lowest point at the pose source's: what rests on its floor rests on it",
    ),
    "pelvis": ("Pelvis on Pelvis", "The result's pelvis on the pose source's pelvis"),
}
DEFAULT_GROUND = "contact"

# fine-tune mode of a sequence -> (label, description)
FINETUNE_MODES = {
    "identity": (
        "Once per Identity",
        "Fine-tune once on a few frames of the clip, then every frame feed-forward",
    ),
    "frame": ("Every Frame", "Fine-tune for every frame (the paper's setting; slow)"),
    "none": ("None", "Feed-forward only (fastest)"),
}
DEFAULT_FINETUNE_MODE = "identity"
DEFAULT_FINETUNE_STEPS = 50  # section 3.4 of the paper: a fine-tune's steps, and a clip's default
# one transfer is refined, not fine-tuned, unless asked: on 60 validation triplets (ExtAnny's
# training identities in held-out poses) the fine-tune with the refinement measured 9.48 mm in
# 1.13 s against 9.40 mm in 0.26 s without it (issue 15: it had to cut the error by 10%)
TRANSFER_FINETUNE_STEPS = 0
KEYFRAMES_FOR_IDENTITY_FINETUNE = 4  # the frames of a clip that the "identity" mode tunes on

# the consensus of ``refine``: on for one transfer, off for sequences (for speed)
REFINE_TRANSFER = True
REFINE_SEQUENCE = False
REFINE_DESCRIPTION = (
    "Combine five answers, weighted: the direct one, the mirrored one, the reverse question "
    "through deformation transfer, and the source's bone turns read by the rig and put on the "
    "identity (about 0.3 s more a body)"
)

# an animation longer than this is written as a mesh cache rather than a shape key per frame
SHAPE_KEY_FRAME_LIMIT = 250

# what the network needs beyond numpy, as pyproject pins it (the Blender installer asks pip for
# the same; a test checks that the two agree)
NETWORK_REQUIREMENTS = {
    "torch": "torch>=2.2",
    "scipy": "scipy>=1.11",
    "safetensors": "safetensors>=0.4",
}
NUMPY_REQUIREMENT = "numpy<2"
