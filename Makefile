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

# The main job on the bundled default: the bundled walk retargeted by the shipped weights onto the
# bundled characters (demo/nit_demo.png), then a small ExtAnny set and its contact sheet.
demo: $(STAMP)
	$(BIN)/nit demo -o demo/nit_demo.png
	$(BIN)/nit make-dataset demo/extanny --identities 6 --poses 10 --weak-identities 6 \
		--weak-poses-per-identity 4 --seed 0 --overwrite
	$(BIN)/nit preview-dataset demo/extanny -o demo/extanny_preview.png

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
