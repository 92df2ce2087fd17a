# Two commands for a fresh machine with python3.11: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test assets clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[train,blender,dev]"
	touch $(STAMP)

# The main job on the bundled default. Until the network ships, it generates a small ExtAnny set
# and draws its contact sheet: demo/extanny_preview.png.
demo: $(STAMP)
	$(BIN)/nit make-dataset demo/extanny --identities 6 --poses 10 --weak-identities 6 \
		--weak-poses-per-identity 4 --seed 0 --overwrite
	$(BIN)/nit preview-dataset demo/extanny -o demo/extanny_preview.png
	$(BIN)/nit dataset-stats demo/extanny

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# Rebuild the shipped template assets from anny (normally never needed: they are committed).
assets: $(STAMP)
	$(BIN)/python -m nit_addon.build_assets

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache
