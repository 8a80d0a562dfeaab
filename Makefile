# Two commands do everything on a fresh machine:
#   make demo   create .venv, install, run the main job on the embedded default mission
#   make test   create .venv if missing, install, run the whole test suite
# Other targets: lint, bench, clean, and models (regenerates the shipped perception
# weights and calibrations from scratch: hours of CPU; never run by `make test` or CI).

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean venv models models-data models-train models-ship

venv: $(STAMP)

# torch is installed first, pinned, so no resolver ever reaches for a CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $(STAMP)

# The main job on the embedded default: the construction-site mission flown on the
# simulated world (PX4-compatible vehicle over UDP, quadruped agent over HTTP) at 20x.
demo: $(STAMP)
	$(VENV)/bin/coglance validate missions/*/
	$(VENV)/bin/coglance run missions/construction-site --speedup 20

# Real PX4 SITL for the px4-marked tests: the workspace's build beside the checkout (or
# at /work/shared for a clone made elsewhere) when it is there; an exported
# COGLANCE_PX4_SIH wins. Without one those tests are skipped with a reason.
PX4_SIH ?= $(firstword $(wildcard $(abspath ../shared/px4-sitl/px4-sih) /work/shared/px4-sitl/px4-sih))

test: $(STAMP)
	COGLANCE_PX4_SIH="$${COGLANCE_PX4_SIH:-$(PX4_SIH)}" $(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .mypy_cache

# ---------------------------------------------------------------------------------------
# make models: simulated datasets -> training -> ONNX export -> held-out evaluation ->
# calibration, written into perception/weights/ (see docs/perception.md).
# Datasets and runs go under $(MODELS_DIR) (git-ignored). Each step is skipped when its
# output exists, so an interrupted run continues; `make models MODELS_DIR=elsewhere` for a
# fresh one. TRAIN_THREADS=1: on a shared 2-core machine one thread trained faster.
MODELS_DIR    ?= runs/models
WEIGHTS       ?= perception/weights
TRAIN_THREADS ?= 1
OCC_EPOCHS    ?= 60
DET_EPOCHS    ?= 52
OCC_ARCH      ?= nano
DET_ARCH      ?= nano-s4
OCC_FLAGS     ?=
DET_FLAGS     ?= --bf16
CG            := $(PY) -m coglance.mission.cli
D             := $(MODELS_DIR)/data

models: models-data models-train models-ship

# Six datasets from distinct master seeds (distinct scenes): occlusion data from the
# drone only (the controller segments aerial survey frames), detector data with 40 %
# ground-robot frames; train+val, a calibration split and a held-out test split each.
# The detector's training scenes hold twice the people (60/ha: more examples per frame);
# its test scenes keep the generator's default density (30/ha). Its calibration scenes
# hold 8 people/ha, as the example missions do: among fewer people the same detector's
# claims are more often false (at 30/ha the threshold certified 43 % false person claims
# on 8/ha scenes), and a calibration on sparse scenes stays valid for denser ones.
models-data: $(STAMP)
	@mkdir -p $(D)
	test -f $(D)/occ-train/summary.json || $(CG) sim dataset --out $(D)/occ-train --frames 3200 --seed 101 --frames-per-scene 10 --ground-fraction 0 --split 0.9,0.1,0 --workers 2 --no-progress
	test -f $(D)/det-train/summary.json || $(CG) sim dataset --out $(D)/det-train --frames 3200 --seed 211 --frames-per-scene 10 --ground-fraction 0.4 --people-per-ha 60 --split 0.9,0.1,0 --workers 2 --no-progress
	test -f $(D)/occ-calib/summary.json || $(CG) sim dataset --out $(D)/occ-calib --frames 640 --seed 102 --frames-per-scene 10 --ground-fraction 0 --split 0,0,1 --workers 2 --no-progress
	test -f $(D)/det-calib/summary.json || $(CG) sim dataset --out $(D)/det-calib --frames 3200 --seed 202 --frames-per-scene 10 --ground-fraction 0.4 --people-per-ha 8 --split 0,0,1 --workers 2 --no-progress
	test -f $(D)/occ-test/summary.json || $(CG) sim dataset --out $(D)/occ-test --frames 640 --seed 103 --frames-per-scene 10 --ground-fraction 0 --split 0,0,1 --workers 2 --no-progress
	test -f $(D)/det-test/summary.json || $(CG) sim dataset --out $(D)/det-test --frames 800 --seed 203 --frames-per-scene 10 --ground-fraction 0.4 --split 0,0,1 --workers 2 --no-progress

# The documented training command; an interrupted run resumes from its last.pt.
models-train: $(STAMP)
	test -f $(MODELS_DIR)/occlusion/done || { $(CG) train occlusion --data $(D)/occ-train --out $(MODELS_DIR)/occlusion --epochs $(OCC_EPOCHS) --arch $(OCC_ARCH) $(OCC_FLAGS) --threads $(TRAIN_THREADS) --no-progress $$(test -f $(MODELS_DIR)/occlusion/last.pt && echo --resume) && touch $(MODELS_DIR)/occlusion/done; }
	test -f $(MODELS_DIR)/detector/done || { $(CG) train detector --data $(D)/det-train --out $(MODELS_DIR)/detector --epochs $(DET_EPOCHS) --arch $(DET_ARCH) $(DET_FLAGS) --threads $(TRAIN_THREADS) --no-progress $$(test -f $(MODELS_DIR)/detector/last.pt && echo --resume) && touch $(MODELS_DIR)/detector/done; }

# Export (checked against PyTorch), evaluate on the held-out test scenes, export the
# calibration scores (false positives as label -1) and calibrate at the paper's levels.
# Stage 1 thresholds objectness x max softmax (the eval's 'confidence' array); a minimum
# support of 100 keeps the sparse top of the grid from stopping the scan at once.
models-ship: $(STAMP)
	@mkdir -p $(WEIGHTS)/eval $(WEIGHTS)/calibration
	$(CG) export --model $(MODELS_DIR)/occlusion/best.pt --onnx $(WEIGHTS)/occlusion.onnx
	$(CG) export --model $(MODELS_DIR)/detector/best.pt --onnx $(WEIGHTS)/detector.onnx
	cp $(MODELS_DIR)/occlusion/best.pt $(WEIGHTS)/occlusion.pt
	cp $(MODELS_DIR)/detector/best.pt $(WEIGHTS)/detector.pt
	$(CG) eval --model $(WEIGHTS)/occlusion.onnx --data $(D)/occ-test --split test --json > $(WEIGHTS)/eval/occlusion_test.json
	$(CG) eval --model $(WEIGHTS)/detector.onnx --data $(D)/det-test --split test --json > $(WEIGHTS)/eval/detector_test.json
	$(CG) eval --model $(WEIGHTS)/occlusion.onnx --data $(D)/occ-calib --split test --export-scores $(MODELS_DIR)/allocation_scores.npz --json > $(WEIGHTS)/eval/occlusion_calib.json
	$(CG) eval --model $(WEIGHTS)/detector.onnx --data $(D)/det-calib --split test --export-scores $(MODELS_DIR)/detection_scores.npz --json > $(WEIGHTS)/eval/detector_calib.json
	$(CG) calibrate $(MODELS_DIR)/allocation_scores.npz --alpha 0.15 --delta 0.1 --epsilon 0.15 --class-names ground,either,both --objectness confidence --min-support 100 --out $(WEIGHTS)/calibration/allocation.json --report $(WEIGHTS)/calibration/allocation --test-fraction 0.3 --seed 0
	$(CG) calibrate $(MODELS_DIR)/detection_scores.npz --alpha 0.2 --delta 0.1 --epsilon 0.2 --objectness confidence --min-support 100 --out $(WEIGHTS)/calibration/detection.json --report $(WEIGHTS)/calibration/detection --test-fraction 0.3 --seed 0
	$(PY) -m coglance.perception.weights.manifest --root $(WEIGHTS) --eval occlusion=$(WEIGHTS)/eval/occlusion_test.json --eval detector=$(WEIGHTS)/eval/detector_test.json --command "make models OCC_EPOCHS=$(OCC_EPOCHS) DET_EPOCHS=$(DET_EPOCHS) OCC_ARCH=$(OCC_ARCH) DET_ARCH=$(DET_ARCH) OCC_FLAGS=$(OCC_FLAGS) DET_FLAGS=$(DET_FLAGS) TRAIN_THREADS=$(TRAIN_THREADS)"
