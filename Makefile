# Two entry points (README): `make demo` and `make test`. Each creates .venv if needed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[dev,sumo,cluster]"
	touch $(VENV)/.installed $@

demo: $(VENV)/.installed
	$(BIN)/neolane run discretionary --incident stopped --inflow 1200 --seeds 10 \
		--trajectories out/demo_fcd.csv --plot out/demo_time_space.png
	$(BIN)/neolane reproduce --runs 3 --out out/reproduction
	@echo "demo outputs: out/reproduction/report.md and its figures (fig1..fig4 .png/.svg),"
	@echo "  out/demo_time_space.png, out/demo_fcd.csv, out/demo_fcd_lanechanges.csv"

test: $(VENV)/.installed-dev
	$(BIN)/python -m pytest

bench: $(VENV)/.installed-dev
	$(BIN)/python -m benchmarks.engine_throughput
	$(BIN)/python -m benchmarks.vs_sumo
	$(BIN)/python -m benchmarks.scaling --plot docs/figures/scaling.png
	$(BIN)/python -m benchmarks.startup
	$(BIN)/python -m benchmarks.reproduction

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
