# oostraj-bench: the two set-up commands are `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    := runs/demo
export OOSTRAJ_HOME ?= $(CURDIR)/runs/cache

.PHONY: demo test bench bench-paper leaderboard clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

# Generate the mini task, evaluate the baselines, train a small OOSTraj model, print the board.
demo: $(STAMP)
	rm -rf $(DEMO)/results
	$(BIN)/oostraj tasks
	$(BIN)/oostraj generate synth-urban-static-mini --out $(DEMO)/data --overwrite
	$(BIN)/oostraj evaluate --task synth-urban-static-mini --data $(DEMO)/data --results $(DEMO)/results \
		--model baselines.geometric:HomographyCV
	$(BIN)/oostraj evaluate --task synth-urban-static-mini --data $(DEMO)/data --results $(DEMO)/results \
		--model baselines.constant:SensorConstant
	$(BIN)/oostraj evaluate --task synth-urban-static-mini --data $(DEMO)/data --results $(DEMO)/results \
		--model baselines.calibrated:CalibratedPinhole
	$(BIN)/oostraj train baselines.learned:OOSTraj --task synth-urban-static-mini --data $(DEMO)/data \
		--out $(DEMO)/oostraj --overwrite --config baselines/configs/oostraj_demo.toml
	$(BIN)/oostraj evaluate --task synth-urban-static-mini --data $(DEMO)/data --results $(DEMO)/results \
		--checkpoint $(DEMO)/oostraj --name OOSTraj
	$(BIN)/oostraj leaderboard --results $(DEMO)/results --out $(DEMO)/leaderboard.md --html $(DEMO)/index.html
	cat $(DEMO)/leaderboard.md

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py
	$(BIN)/python benchmarks/training.py

# The default OOSTraj config against the paper-size one, trained for the same 5 minutes each.
bench-paper: $(STAMP)
	$(BIN)/python benchmarks/training.py --paper-budget 5

# Regenerate the published board: synth-urban-static-v1 with every geometric baseline and the
# oracle, the other v1 tasks with the two main geometric baselines and the oracle, then the
# paper's Tables 1-3 (18 learned models x 2 tasks x 3 seeds; resumable: models
# with a record for the current data are skipped, so delete leaderboard/results to redo them).
PLAN := baselines/configs/paper_tables.toml
OTHER_TASKS := synth-urban-masked-v1 synth-urban-ego-v1 synth-highway-ego-v1
leaderboard: $(STAMP)
	$(BIN)/oostraj generate synth-urban-static-v1 --workers 2 --out runs/v1 --overwrite
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.geometric:HomographyCV
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.calibrated:CalibratedPinhole
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.geometric:HomographyCV --config baselines/configs/homography_dlt.toml \
		--name HomographyCV-dlt
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.constant:SensorConstant
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.constant:SensorConstant --config baselines/configs/sensor_position.toml \
		--name SensorConstant-position
	$(BIN)/oostraj evaluate --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results \
		--model baselines.kalman:KalmanHomography
	$(BIN)/oostraj oracle --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results
	for t in $(OTHER_TASKS); do \
		$(BIN)/oostraj evaluate --task $$t --workers 2 --results leaderboard/results --model baselines.calibrated:CalibratedPinhole && \
		$(BIN)/oostraj evaluate --task $$t --results leaderboard/results --model baselines.geometric:HomographyCV && \
		$(BIN)/oostraj oracle --task $$t --results leaderboard/results || exit 1; \
	done
	$(BIN)/oostraj run-plan $(PLAN) --results leaderboard/results --data synth-urban-static-v1=runs/v1 --workers 2
	$(BIN)/oostraj leaderboard --results leaderboard/results --out leaderboard/README.md --html leaderboard/index.html \
		--plan $(PLAN)

clean:
	rm -rf runs $(VENV)
