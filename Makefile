# Two commands for a fresh machine with python3.11: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test assets data train ablations zip clean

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
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# Rebuild the shipped template assets from anny (normally never needed: they are committed).
assets: $(STAMP)
	$(BIN)/python -m nit_addon.lab.build_assets

# The datasets (the default ExtAnny, whose test sets the README reports, the larger labelled set
# nit-v4 and nit-v5 train on, a small one whose extreme identities validate the refinement's gate,
# the set with wide identities and hard poses nit-v6 and nit-v7 train on, the hard validation
# set, a validation set of dressed identities that chose where refined results stand, and the set
# like the wide one whose poses move the shoulder girdle, nit-v10's, and the same with a third of its
# identities dressed, nit-v11's, a run not shipped: the research log of 2026-12-24; and four sets
# that no run trains on, whose readings the turn corrector is fitted on: extanny-corr, -corr2, -corr3, and
# -corr4, whose poses also make free turns (a foot about the vertical, an arm bone about its length),
# with a small validation set of such poses, extanny-fval), the girdled set with free turns in half
# its poses, nit-v12's, a run not shipped (the research log, late on 2026-12-24), and
# the chain of runs behind the shipped weights, each resumable and deterministic: nit-v1
# from scratch, nit-v3 from nit-v1, nit-v4 from nit-v3, nit-v5 from nit-v4, nit-v6 from nit-v5,
# nit-v7 from 0.7 nit-v6 + 0.3 nit-v5 (the weights shipped until 2026-12-19), nit-v8 from
# 0.5 nit-v7 + 0.5 that average (the weights shipped until late on 2026-12-21, runs/nit-v7/shipped),
# nit-v10 from 0.5 nit-v8 + 0.5 runs/nit-v7/shipped (shipped until the evening of 2026-12-21,
# runs/nit-v8/shipped) on the set whose shoulder girdles move; the shipped weights are 0.5 nit-v10 +
# 0.5 runs/nit-v8/shipped (see the README).
data: $(STAMP)
	$(BIN)/nit make-dataset data/extanny --seed 0 --overwrite
	$(BIN)/nit make-dataset data/extanny-train --identities 64 --poses 96 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --seed 1 --overwrite
	$(BIN)/nit make-dataset data/extanny-val --identities 8 --poses 10 --weak-identities 0 --test-identities 3 \
		--test-poses 4 --extreme-identities 6 --dressed-identities 0 --motion-frames 0 --seed 11 --overwrite
	$(BIN)/nit make-dataset data/extanny-wide --identities 64 --poses 80 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.4 --seed 2 --overwrite
	$(BIN)/nit make-dataset data/extanny-hard --identities 8 --poses 18 --weak-identities 0 --test-identities 6 \
		--test-poses 16 --extreme-identities 4 --dressed-identities 0 --motion-frames 0 --pose-set hard \
		--seed 13 --overwrite
	$(BIN)/nit make-dataset data/extanny-dval --identities 4 --poses 10 --weak-identities 0 --test-identities 2 \
		--test-poses 4 --extreme-identities 0 --dressed-identities 6 --motion-frames 0 --seed 17 --overwrite
	$(BIN)/nit make-dataset data/extanny-girdle --identities 64 --poses 80 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.4 --girdle 0.6 --seed 3 --overwrite
	$(BIN)/nit make-dataset data/extanny-dressed --identities 64 --poses 80 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.4 --girdle 0.6 --dressed 0.35 --seed 4 --overwrite
	for s in 21 22 23; do n=$$([ $$s = 21 ] && echo corr || echo corr$$((s - 20))); \
		$(BIN)/nit make-dataset data/extanny-$$n --identities 48 --poses 41 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.5 --girdle 0.6 --seed $$s --overwrite || exit 1; done
	$(BIN)/nit make-dataset data/extanny-corr4 --identities 48 --poses 41 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.5 --girdle 0.6 --free-turns 0.8 --seed 24 --overwrite
	$(BIN)/nit make-dataset data/extanny-fval --identities 8 --poses 10 --weak-identities 0 --test-identities 3 \
		--test-poses 4 --extreme-identities 6 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--girdle 0.6 --free-turns 0.8 --seed 29 --overwrite
	$(BIN)/nit make-dataset data/extanny-free --identities 64 --poses 80 --weak-identities 0 --test-identities 2 \
		--test-poses 2 --extreme-identities 0 --dressed-identities 0 --motion-frames 0 --pose-set mixed \
		--wide-identities 0.4 --girdle 0.6 --free-turns 0.5 --seed 5 --overwrite

V4_STEPS ?= 6678
V5_STEPS ?= 9652
V6_STEPS ?= 7387
V7_STEPS ?= 4966
V8_STEPS ?= 3087
V10_STEPS ?= 2200
train: $(STAMP)
	$(BIN)/nit train --config configs/nit-v1.json --out runs/nit-v1 --max-steps 6301
	$(BIN)/nit export-weights runs/nit-v1 -o runs/nit-v1/nit-v1.safetensors
	$(BIN)/nit train --config configs/nit-v3.json --out runs/nit-v3 --max-steps 1264
	$(BIN)/nit export-weights runs/nit-v3 -o runs/nit-v3/nit-v3.safetensors
	$(BIN)/nit train --config configs/nit-v4.json --out runs/nit-v4 --max-steps $(V4_STEPS)
	$(BIN)/nit export-weights runs/nit-v4 -o runs/nit-v4/nit-v4.safetensors
	$(BIN)/nit train --config configs/nit-v5.json --out runs/nit-v5 --max-steps $(V5_STEPS)
	$(BIN)/nit export-weights runs/nit-v5 -o runs/nit-v5/nit-v5.safetensors
	$(BIN)/nit train --config configs/nit-v6.json --out runs/nit-v6 --max-steps $(V6_STEPS)
	$(BIN)/nit export-weights runs/nit-v6 -o runs/nit-v6/nit-v6.safetensors
	$(BIN)/nit export-weights runs/nit-v6 -o runs/nit-v6/shipped.safetensors \
		--average-with runs/nit-v5/nit-v5.safetensors --average-weight 0.3
	$(BIN)/nit train --config configs/nit-v7.json --out runs/nit-v7 --max-steps $(V7_STEPS)
	$(BIN)/nit export-weights runs/nit-v7 -o runs/nit-v7/nit-v7.safetensors
	$(BIN)/nit export-weights runs/nit-v7 -o runs/nit-v7/shipped.safetensors \
		--average-with runs/nit-v6/shipped.safetensors --average-weight 0.5
	$(BIN)/nit train --config configs/nit-v8.json --out runs/nit-v8 --max-steps $(V8_STEPS)
	$(BIN)/nit export-weights runs/nit-v8 -o runs/nit-v8/nit-v8.safetensors
	$(BIN)/nit export-weights runs/nit-v8 -o runs/nit-v8/shipped.safetensors \
		--average-with runs/nit-v7/shipped.safetensors --average-weight 0.5
	$(BIN)/nit train --config configs/nit-v10.json --out runs/nit-v10 --max-steps $(V10_STEPS)
	$(BIN)/nit export-weights runs/nit-v10 -o runs/nit-v10/nit-v10.safetensors
	$(BIN)/nit export-weights runs/nit-v10 -o runs/nit-v10/shipped.safetensors \
		--average-with runs/nit-v8/shipped.safetensors --average-weight 0.5
	$(BIN)/python -m nit_addon.lab.build_corrector data/extanny-corr data/extanny-corr2 data/extanny-corr3 \
		data/extanny-corr4 --weights runs/nit-v10/shipped.safetensors
	$(BIN)/nit evaluate --dataset data/extanny --weights runs/nit-v10/shipped.safetensors --max-triplets 40 \
		--json docs/eval.json --plot docs/curve.png --sheet docs/sheet.png
	$(BIN)/nit evaluate --dataset data/extanny --weights runs/nit-v10/shipped.safetensors --set motion --json docs/eval.json
	$(BIN)/nit export-weights runs/nit-v10 -o nit_addon/assets/nit_weights.safetensors --metrics docs/eval.json \
		--average-with runs/nit-v8/shipped.safetensors --average-weight 0.5

# The ablations of the README (one core each; resumable like any run): the paper's base (offsets on the
# source) at the shipped run's budget, and the supervision levels at 1,500 steps; then their errors.
ABLATIONS := ablation-source ablation-sup-none ablation-sup-one ablation-sup-full
ablations: $(STAMP)
	$(BIN)/nit train --config configs/nit-v1.json --base source --max-steps 6301 --out runs/ablation-source --quiet
	$(BIN)/nit train --config configs/nit-v1.json --labelled-fraction 0 --max-steps 1500 --out runs/ablation-sup-none --quiet
	$(BIN)/nit train --config configs/nit-v1.json --labelled-fraction 0.01 --max-steps 1500 --out runs/ablation-sup-one --quiet
	$(BIN)/nit train --config configs/nit-v1.json --max-steps 1500 --out runs/ablation-sup-full --quiet
	for r in $(ABLATIONS); do \
		$(BIN)/nit export-weights runs/$$r -o runs/$$r/weights.safetensors && \
		$(BIN)/nit evaluate --dataset data/extanny --weights runs/$$r/weights.safetensors --set pose-test \
			--set id-test --max-triplets 40 --json runs/$$r/eval.json; done

# The extension zip, built and validated by Blender's own tool (from the bpy wheel): dist/nit-<version>.zip
EXT_TOOL = $(VENV)/lib/python3.11/site-packages/bpy/5.0/scripts/addons_core/bl_pkg/cli/blender_ext.py
zip: $(STAMP)
	mkdir -p dist
	$(BIN)/python $(EXT_TOOL) validate .
	$(BIN)/python $(EXT_TOOL) build --source-dir . --output-dir dist

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache
