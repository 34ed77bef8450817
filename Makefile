# One-command set-up: every target creates .venv on first use (pinned requirements.txt plus
# the workspace packages, editable), and later calls reuse it.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
PKGS   := fire_env uav_density_controller charger_planner px4_bridge ground_station firefleet
STAMP  := $(VENV)/.installed
OUT    ?= out/demo
# The rerun CLI and SDK would ask for anonymous usage data on first use; this stack never sends it.
export RERUN_TELEMETRY_ENABLED := false
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv demo test bench study lock clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),ros_ws/src/$(p)/setup.py)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps \
		--no-build-isolation $(foreach p,$(PKGS),-e ros_ws/src/$(p))
	touch $@

# The main job: the paper's 4-drone experiment as a decentralized mission over DDS (every node
# its own process, real time: about 2 minutes) in the built-in simulator, beside the same fire
# with no drones; summaries (with every time series), plots, each node's log, the ground
# station's rerun recording (firefleet view $(OUT)/mission.rrd) and PNG maps.
demo: $(STAMP)
	$(BIN)/firefleet mission --scenario experiment --drones 4 --controller decentralized \
		--out $(OUT) --json $(OUT)/mission.json --plot $(OUT)/mission.png \
		--record $(OUT)/mission.rrd --snapshots $(OUT)/maps --snapshot-times 0,5,10,30,110
	$(BIN)/firefleet simulate --scenario experiment --controller none \
		--json $(OUT)/baseline.json --plot $(OUT)/baseline.png
	@echo "results in $(OUT)/"

# The paper's simulation study (Fig. 4): 100 seeds x 5 team sizes x 2 controllers + baseline,
# and the clustered controller (ours: the paper's suggested improvement) on the same seeds.
study: $(STAMP)
	$(BIN)/firefleet study --seeds 100 --controllers decentralized centralized clustered \
		--out out/study --json out/study/study.json

test: $(STAMP)
	$(BIN)/python -m pytest tests

bench: $(STAMP)
	$(BIN)/firefleet bench fire --json out/bench/fire.json

# Regenerate the full lock from requirements.in (needs the package index).
lock:
	$(PYTHON) -m pip install --dry-run --ignore-installed --quiet --report out/lock-report.json \
		-r requirements.in
	$(PYTHON) tools/lock_from_report.py out/lock-report.json > requirements.txt

clean:
	rm -rf $(VENV) out build install log
