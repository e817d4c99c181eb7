# Thin Makefile: it owns the virtual environment and calls the `repro` CLI; all logic lives in repro/.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: all venv figures test test-slow test-all check bench vehicle data mutation clean-results

all: figures

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,fly,vehicle]'
	touch $(STAMP)

venv: $(STAMP)

## figures: run every config, write every figure and paper_check/REPORT.md
figures: $(STAMP)
	$(BIN)/repro figures --all --out figures --results results --report paper_check/REPORT.md

## test: the default test run (fast tiers; the slow paper scenarios are `make test-all`)
test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -q

## test-slow: the slow tier only (the full-length paper runs and their regression; .ci/run runs it after `make test`)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

## check: Theorem 3.1 table for every topology of every config
check: $(STAMP)
	$(BIN)/repro check

## bench: measured benchmarks -> BENCHMARKS.md, benchmarks.json, figures/bench_*.png (installs the [bench] extra)
BENCH_STAMP := $(VENV)/.installed-bench
$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,fly,bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/repro bench all --json benchmarks.json --markdown BENCHMARKS.md --figures figures

## vehicle: the scenarios flown by RotorPy's Crazyflie (configs/vehicle/, minutes of CPU: not in `make figures`),
## each with the fragment the step test just identified (the same values as configs/vehicle/crazyflie.toml)
VEHICLE_CONFIGS := hexagon letters hardware crossing hexagon_crosswind
vehicle: $(STAMP)
	$(BIN)/repro steptest configs/scenarios/hexagon.toml --set 'plant.kind="rotorpy"' --out results/vehicle/steptest
	$(BIN)/repro identify results/vehicle/steptest --toml results/vehicle/identified.toml
	for c in $(VEHICLE_CONFIGS); do $(BIN)/repro simulate configs/vehicle/$$c.toml --include results/vehicle/identified.toml --out results/vehicle/$$c --no-progress || exit 1; done

## data: regenerate the shipped logs of data/ that the current code or configs would fly differently (data/logs.toml;
## the others are kept: their data/*.json provenance matches). Under a minute: the RotorPy flight is the long one.
data: $(STAMP)
	$(BIN)/repro data

## mutation: mutation testing of the claim evaluators, the verdict and the metrics (mutmut 3, [tool.mutmut] in
## pyproject.toml; minutes of CPU, under nice) -> docs/mutation.md
MUTATION_STAMP := $(VENV)/.installed-mutation
$(MUTATION_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,fly,vehicle,mutation]'
	touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	REPRO_TEST_TEARDOWN=1 nice -n 10 $(BIN)/mutmut run --max-children 2 || true
	$(BIN)/python .ci/mutation_report.py --out docs/mutation.md

clean-results:
	rm -rf results
