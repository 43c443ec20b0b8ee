# oostraj-bench: the two set-up commands are `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
DEMO    := runs/demo
export OOSTRAJ_HOME ?= $(CURDIR)/runs/cache

.PHONY: demo test bench bench-paper leaderboard leaderboard-v2 leaderboard-v1 clean lock check-identities

# Every package at the version of the lock (constraints.txt; `make lock` updates it).
LOCK    := constraints.txt
$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c $(LOCK) torch==2.13.0
	$(BIN)/pip install --quiet -c $(LOCK) -e '.[test]'
	touch $(STAMP)

# Resolve pyproject.toml afresh (no constraints) in a scratch venv and write its versions as the
# lock; then `make test` and `python benchmarks/check_identities.py --minis` before committing it.
lock:
	rm -rf .venv-lock && $(PY) -m venv .venv-lock
	.venv-lock/bin/pip install --quiet --upgrade pip
	.venv-lock/bin/pip install --quiet torch==2.13.0
	.venv-lock/bin/pip install --quiet -e '.[test]'
	{ sed -n '/^#/p' $(LOCK); .venv-lock/bin/pip freeze --exclude-editable | sed 's/+cpu$$//'; } > $(LOCK).new
	mv $(LOCK).new $(LOCK) && rm -rf .venv-lock

# Regenerate every registered synthetic task and compare its identity with identities.json
# (hours: the full tasks; `python benchmarks/check_identities.py --minis` takes minutes).
check-identities: $(STAMP)
	$(BIN)/python benchmarks/check_identities.py --workers 2

# The demo, in two acts (baselines/configs/demo.toml, fits side by side on both cores):
# 1. a camera per scene (synth-urban-static-v3-mini): reading a camera from a handful of pairs,
# geometry (CalibratedPinhole, RigPose) is well below the floors, though far from the true-camera
# reference, and the learned models sit at the floor; 2. one fixed camera for every scene (the paper's regime,
# synth-urban-static-fixed-v3-mini): OOSTraj and a vanilla GRU with the paper's inputs learn the
# camera by heart. Then a small OOSTraj is trained, kept as a checkpoint and scored from it, and
# the board is printed.
MINI := synth-urban-static-v3-mini
FIXED_MINI := synth-urban-static-fixed-v3-mini
demo: $(STAMP)
	rm -rf $(DEMO)/results
	$(BIN)/oostraj tasks
	$(BIN)/oostraj generate $(MINI) --out $(DEMO)/data --overwrite --workers 2
	$(BIN)/oostraj generate $(FIXED_MINI) --out $(DEMO)/fixed --overwrite --workers 2
	$(BIN)/oostraj run-plan baselines/configs/demo.toml --results $(DEMO)/results --workers 2 \
		--data $(MINI)=$(DEMO)/data --data $(FIXED_MINI)=$(DEMO)/fixed
	$(BIN)/oostraj reference --data $(DEMO)/data --results $(DEMO)/results
	$(BIN)/oostraj reference --data $(DEMO)/fixed --results $(DEMO)/results
	$(BIN)/oostraj train baselines.learned:OOSTraj --data $(DEMO)/data \
		--out $(DEMO)/oostraj --overwrite --config baselines/configs/oostraj_demo.toml
	$(BIN)/oostraj evaluate --data $(DEMO)/data --results $(DEMO)/results \
		--checkpoint $(DEMO)/oostraj --name OOSTraj
	$(BIN)/oostraj leaderboard --results $(DEMO)/results --out $(DEMO)/leaderboard.md --html $(DEMO)/index.html
	cat $(DEMO)/leaderboard.md

# Two test processes, one per core (pytest-xdist), each test file in one of them (module fixtures
# are built once); tests/conftest.py keeps each to one BLAS/torch thread.
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py
	$(BIN)/python benchmarks/training.py
	$(BIN)/python benchmarks/windows.py
	$(BIN)/python benchmarks/batch_check.py
	$(BIN)/python benchmarks/verify_cost.py

# The default OOSTraj config against the paper-size one, trained for the same 5 minutes each.
bench-paper: $(STAMP)
	$(BIN)/python benchmarks/training.py --paper-budget 5

# Regenerate the published board. The v3 tasks (held-out maps, per-scene rigs with the intrinsics
# given, no camera in the coordinates, shared GPS error, a phone share): the floors, the control,
# the geometric baselines, RigPose and the default OOSTraj (3 seeds) of baselines/configs/board_v3.toml
# and board_ego_v3.toml (keeping the seed-0 OOSTraj and RigPose models in leaderboard/checkpoints),
# Table 1 on the fixed-camera task (paper_table1_fixed_v3.toml), then the paper's Tables 1-3 on the
# five other v3 tasks (paper_tables_v3.toml: 54 fits per task, days of CPU on two cores;
# resumable: entries with a record for the task's current data are skipped), then the
# true-camera reference of each task. The v2 and v1 records stay on the board, deprecated and
# folded; `make leaderboard-v2` and `make leaderboard-v1` redo them.
V3_PLAN := baselines/configs/board_v3.toml
EGO_V3_PLAN := baselines/configs/board_ego_v3.toml
V3_TASKS := synth-urban-static-v3 synth-urban-masked-v3 synth-urban-static-calib-v3 synth-urban-ego-v3 \
	synth-highway-ego-v3 synth-urban-static-fixed-v3
TABLES_V3 := baselines/configs/paper_tables_v3.toml
TABLE1_FIXED_V3 := baselines/configs/paper_table1_fixed_v3.toml
V2_PLAN := baselines/configs/board_v2.toml
EGO_PLAN := baselines/configs/board_ego_v2.toml
V2_TASKS := synth-urban-static-v2 synth-urban-masked-v2 synth-urban-static-calib-v2 synth-urban-ego-v2 \
	synth-highway-ego-v2 synth-urban-static-fixed-v2
PLAN := baselines/configs/paper_tables.toml
TABLES_V2 := baselines/configs/paper_tables_v2.toml
TABLE1_FIXED := baselines/configs/paper_table1_fixed.toml
CHECKPOINTS := --checkpoints leaderboard/checkpoints --keep
BOARD_PLANS := --plan $(TABLES_V3) --plan $(TABLE1_FIXED_V3) --plan $(TABLES_V2) --plan $(TABLE1_FIXED) --plan $(PLAN)
leaderboard: $(STAMP)
	for t in $(V3_TASKS); do \
		$(BIN)/oostraj reference --task $$t --results leaderboard/results || exit 1; \
	done
	$(BIN)/oostraj run-plan $(V3_PLAN) --results leaderboard/results --workers 2 $(CHECKPOINTS) "OOSTraj,RigPose,WindowRigPose,WindowRigPose (shared GPS + rig check),RigRefine"
	$(BIN)/oostraj run-plan $(EGO_V3_PLAN) --results leaderboard/results --workers 2 $(CHECKPOINTS) OOSTraj,RigPose
	$(BIN)/oostraj run-plan $(TABLE1_FIXED_V3) --results leaderboard/results --workers 2
	$(BIN)/oostraj run-plan $(TABLES_V3) --results leaderboard/results --workers 2
	$(BIN)/python docs/scene_figures.py
	$(BIN)/oostraj leaderboard --results leaderboard/results --out leaderboard/README.md --html leaderboard/index.html \
		$(BOARD_PLANS)

# The v2 board (deprecated tasks): the same plans on the v2 tasks.
leaderboard-v2: $(STAMP)
	$(BIN)/oostraj run-plan $(V2_PLAN) --results leaderboard/results --workers 2
	$(BIN)/oostraj run-plan $(EGO_PLAN) --results leaderboard/results --workers 2
	$(BIN)/oostraj run-plan $(TABLE1_FIXED) --results leaderboard/results --workers 2
	$(BIN)/oostraj run-plan $(TABLES_V2) --results leaderboard/results --workers 2
	for t in $(V2_TASKS); do \
		$(BIN)/oostraj reference --task $$t --results leaderboard/results || exit 1; \
	done
	$(BIN)/oostraj leaderboard --results leaderboard/results --out leaderboard/README.md --html leaderboard/index.html \
		$(BOARD_PLANS)

# The v1 board: synth-urban-static-v1 with every geometric baseline and the reference, the other
# v1 tasks with the two main geometric baselines and the reference, then the paper's Tables 1-3
# (18 learned models x 4 tasks x 3 seeds; resumable).
OTHER_TASKS := synth-urban-masked-v1 synth-urban-ego-v1 synth-highway-ego-v1
leaderboard-v1: $(STAMP)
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
	$(BIN)/oostraj reference --task synth-urban-static-v1 --data runs/v1 --results leaderboard/results
	for t in $(OTHER_TASKS); do \
		$(BIN)/oostraj evaluate --task $$t --workers 2 --results leaderboard/results --model baselines.calibrated:CalibratedPinhole && \
		$(BIN)/oostraj evaluate --task $$t --results leaderboard/results --model baselines.geometric:HomographyCV && \
		$(BIN)/oostraj reference --task $$t --results leaderboard/results || exit 1; \
	done
	$(BIN)/oostraj run-plan $(PLAN) --results leaderboard/results --data synth-urban-static-v1=runs/v1 --workers 2

clean:
	rm -rf runs $(VENV)
