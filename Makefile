# Two entry points (README): `make demo` and `make test`. Each creates .venv if needed and
# installs the pinned versions of constraints.txt (reproducible installs).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
CONSTRAINTS := constraints.txt

.PHONY: demo test bench clean constraints browser

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml $(CONSTRAINTS) | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml $(CONSTRAINTS) | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e ".[dev,sumo,cluster,rl]"
	touch $(VENV)/.installed $@

# headless Chromium for the viewer's browser tests (tests/test_viewer_browser.py, driven by
# Playwright with this browser; Playwright downloads none): Debian's package, installed with
# apt-get when missing (CI runs as root on Debian); elsewhere install it by hand
browser:
	@command -v chromium >/dev/null 2>&1 || { \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
			echo "installing chromium (apt-get) for the viewer's browser tests"; \
			DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
			DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
		else echo "no chromium: the viewer's browser tests will be skipped (apt-get install chromium)"; fi; }

# regenerate the pins from the dev environment (after changing pyproject.toml's dependencies)
constraints: $(VENV)/.installed-dev
	{ sed -n '1,3p' $(CONSTRAINTS); $(BIN)/python -m pip freeze --exclude-editable | \
		grep -v -e '^#' -e '^-e' -e '^neolane=='; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)

demo: $(VENV)/.installed
	$(BIN)/neolane run discretionary --incident stopped --inflow 1200 --seeds 10 \
		--trajectories out/demo_fcd.csv --plot out/demo_time_space.png
	$(BIN)/neolane reproduce --runs 3 --out out/reproduction
	@echo "demo outputs: out/reproduction/report.md and its figures (fig1..fig4 .png/.svg),"
	@echo "  out/demo_time_space.png, out/demo_fcd.csv, out/demo_fcd_lanechanges.csv"

# the parity, property and SUMO-adapter tests again with numba's bounds checks on (an index
# out of bounds raises IndexError instead of reading or writing past an array); numba's cache
# does not key on the bounds checks, so they compile into their own cache folder
BOUNDSCHECK_CACHE := .numba-boundscheck
BOUNDSCHECK_TESTS := tests/test_properties.py \
	"tests/test_reference_parity.py::test_stopped_incident[1-0.2]" \
	tests/test_reference_parity.py::test_off_ramp_routed_vehicles \
	"tests/test_reference_parity.py::test_neo_cavs_with_detection_noise[stopped-near-ramp]" \
	"tests/test_reference_parity.py::test_four_lanes_polite_humans_and_other_delta[11]" \
	"tests/test_reference_parity.py::test_keep_right_model[cavs-neo-ramp-1]" \
	"tests/test_lane_change_options.py::test_engine_equals_reference_with_every_option_on[1]" \
	tests/test_sumo.py::test_decide_lane_changes_without_sumo \
	tests/test_sumo_decisions.py::test_blocked_vehicle_changes_away_from_a_stopped_incident \
	tests/test_sumo_decisions.py::test_no_change_into_an_occupied_gap \
	tests/test_sumo.py::test_run_sumo_shape_and_metrics \
	tests/test_sumo.py::test_failures_for_routed_vehicles_that_cannot_reach_lane_0 \
	"tests/test_reference_corridor.py::test_engine_equals_reference_on_corridor_roads[corridor-realistic-0.3]"

# the suite runs on TEST_WORKERS processes (pytest-xdist; at most 4: each compiles what its
# test files need and holds about 1.5 GB), whole test files per worker (module fixtures once)
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 4 ] && n=4; echo $$n)
PYTEST_PARALLEL := -n $(TEST_WORKERS) --dist loadfile

test: $(VENV)/.installed-dev browser
	$(BIN)/python -m pytest $(PYTEST_PARALLEL)
	NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=$(BOUNDSCHECK_CACHE) $(BIN)/python -m pytest -q \
		$(PYTEST_PARALLEL) $(BOUNDSCHECK_TESTS)

bench: $(VENV)/.installed-dev
	$(BIN)/python -m benchmarks.engine_throughput
	$(BIN)/python -m benchmarks.vs_sumo
	$(BIN)/python -m benchmarks.scaling --plot docs/figures/scaling.png
	$(BIN)/python -m benchmarks.startup
	$(BIN)/python -m benchmarks.reproduction

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis $(BOUNDSCHECK_CACHE)
