# Two commands for a fresh machine with python3.11: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test assets data train clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[train,blender,dev]"
	touch $(STAMP)

# The main job on the bundled default: a Blender scene from the bundled characters, the walk
# retargeted and a morph made by the shipped weights through the add-on's operators, saved as
# demo/nit_demo.blend and rendered to demo/nit_demo.png (Cycles, CPU); then the walk as a frame sheet.
demo: $(STAMP)
	$(BIN)/python nit_demo.py -o demo/nit_demo.blend --png demo/nit_demo.png
	$(BIN)/nit demo -o demo/nit_walk_sheet.png

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# Rebuild the shipped template assets from anny (normally never needed: they are committed).
assets: $(STAMP)
	$(BIN)/python -m nit_addon.build_assets

# The training set and a training run of the shipped weights (resumable: run it again to continue).
data: $(STAMP)
	$(BIN)/nit make-dataset data/extanny --seed 0 --overwrite

train: $(STAMP)
	$(BIN)/nit train --config configs/nit-v1.json --out runs/nit-v1

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache
