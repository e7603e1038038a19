# The two set-up commands: `make demo` and `make test`. Both create .venv from
# pyproject.toml on first use (and again whenever pyproject.toml changes).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Foxglove's own client libraries (npm), which the Foxglove tests run with node,
# installed from tests/node/package-lock.json.
NODE_STAMP := tests/node/node_modules/.installed
MAVPROXY = $(shell $(PYTHON) -c "import tomllib; print(tomllib.load(open('pyproject.toml', 'rb'))['tool']['auvrig']['test-tools']['mavproxy'])")

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	# MAVProxy, the ground station the MAVLink tests drive, at the version pinned in
	# pyproject.toml ([tool.auvrig.test-tools]), without its GUI dependencies.
	$(BIN)/python -m pip install --quiet --no-deps "mavproxy==$(MAVPROXY)"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/auvrig demo

$(NODE_STAMP): tests/node/package-lock.json
	cd tests/node && npm ci --no-audit --no-fund --loglevel=error
	touch $(NODE_STAMP)

# The suite in two parts: every test but the real-time ones on TEST_WORKERS
# processes (a test file stays on one worker, so its module fixtures are built
# once), then the real-time ones alone, so a neighbour's work does not count as
# the loop's. Both parts run; either failing fails the target. A Foxglove test
# whose npm client is missing fails here (AUVRIG_REQUIRE_NODE) rather than skips.
TEST_WORKERS ?= 2
test: $(STAMP) $(NODE_STAMP)
	$(BIN)/ruff check .
	@status=0; \
	AUVRIG_REQUIRE_NODE=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile \
		-m "not realtime" || status=$$?; \
	$(BIN)/python -m pytest -q -m realtime || status=$$?; \
	exit $$status

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/sim_speed.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache tests/node/node_modules
