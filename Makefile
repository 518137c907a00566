# mvpose — batch entry points.  `make help` lists them.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SHARED ?= ../shared
OUT ?= out

.PHONY: help install test test-fast coverage lint format bench bench-paper bench-paper-fast bench-trees demo real real-detect platform12 clean

help:  ## list targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python  ## create .venv and install mvpose with its test tools
	$(BIN)/pip install -q -e '.[test]'

test:  ## the test suite, JIT on (the README's test command)
	$(BIN)/pytest -q

test-fast:  ## the suite without the slow tests
	$(BIN)/pytest -q -m "not slow"

coverage:  ## coverage with NUMBA_DISABLE_JIT=1 so kernel bodies are measured too
	NUMBA_DISABLE_JIT=1 $(BIN)/pytest -q -m "not slow" --cov --cov-report=term-missing:skip-covered

lint:  ## ruff lint and format check
	$(BIN)/ruff check mvpose cli tests benchmarks scripts
	$(BIN)/ruff format --check mvpose cli tests benchmarks scripts

format:  ## apply ruff formatting and fixes
	$(BIN)/ruff check --fix mvpose cli tests benchmarks
	$(BIN)/ruff format mvpose cli tests benchmarks

bench:  ## benchmarks: print time per call / per frame for each stage
	$(BIN)/python benchmarks/run_all.py

MOCAP := $(wildcard $(SHARED)/data/mocap-bandai-namco/bvh)

platform12:  ## the 12-sequence simulated benchmark (mocap-driven when $(SHARED) holds the motion-capture takes)
	$(BIN)/mvpose simulate --config configs/sim/platform12.toml --out $(OUT)/platform12 --preview -j 2 \
		$(if $(MOCAP),--motion-bvh $(MOCAP))

bench-paper:  ## the paper's experiments (§4) on platform-12: reports/table1.md, table2.md, table4.md, plots
	$(BIN)/python benchmarks/paper_experiments.py --out reports --work $(OUT)/paper $(if $(MOCAP),--motion-bvh $(MOCAP)) \
		$(if $(PLATFORM),--platform $(PLATFORM)) $(if $(LIBRARY),--library $(LIBRARY))

bench-paper-fast:  ## the same on 3 sequences, 30 frames and the tiny library (into $(OUT)/paper-fast/report)
	$(BIN)/python benchmarks/paper_experiments.py --out $(OUT)/paper-fast/report --work $(OUT)/paper-fast \
		--sequences 3 --frames 0:30 --folds 3 --library-preset tiny $(if $(MOCAP),--motion-bvh $(MOCAP)) \
		$(if $(PLATFORM),--platform $(PLATFORM)) $(if $(LIBRARY),--library $(LIBRARY))

bench-trees:  ## Fig. 9 (§4.1): hybrid vs joint-angle k-means tree -> reports/fig9 (LIBRARY_CONFIG= to pick a preset)
	$(BIN)/python benchmarks/tree_comparison.py --out reports/fig9 --work $(OUT)/fig9 \
		$(if $(LIBRARY_CONFIG),--library-config $(LIBRARY_CONFIG))

demo:  ## the README's main job on the embedded default data
	bash scripts/demo.sh $(OUT)

real:  ## real footage end to end: the Pose2Sim trial -> $(OUT)/real (estimate, exports, overlay video)
	bash scripts/real_trial.sh "$(SEQ)" $(OUT)/real

real-detect:  ## the same, detecting 2D keypoints first where the trial has none (MediaPipe, in .venv-keypoints)
	DETECT=1 bash scripts/real_trial.sh "$(SEQ)" $(OUT)/real

clean:
	rm -rf $(OUT) .pytest_cache .ruff_cache .coverage htmlcov
	find mvpose cli -name '*.nbi' -delete -o -name '*.nbc' -delete  # numba caches (stale across modules)
