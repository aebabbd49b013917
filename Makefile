# The two commands a new user needs: `make demo` and `make test`. Both build .venv from scratch if needed.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-long test-all lint bench bench-compare soak clean

$(BIN)/python:
	$(PY) -m venv $(VENV) || python3 -m venv $(VENV)

# torch==2.13.0 first (the CPU build on disk): a later extra never pulls a CUDA build.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[train,sim,dev,fleet]'
	touch $(STAMP)

# The main job: the whole fleet as real processes (3 x follow-onboard, 1 x follow-fleet) against emulated
# lidars and motor controllers on pseudo-terminals, zenoh on 127.0.0.1, the shipped model.
DEMO_ARGS ?= --scenario crowd --robots 3 --duration 60 --out out/demo
demo: $(STAMP)
	$(BIN)/follow-sim run $(DEMO_ARGS)

# Not in CI: 30 min of the demo fleet; memory of every process after 5 min vs at the end, tracebacks in the logs.
SOAK_ARGS ?= --scenario crowd --robots 3 --duration 1800 --soak-warmup 300 --redesignate-after 15 --no-record \
             --out out/soak
soak: $(STAMP)
	$(BIN)/follow-sim run $(SOAK_ARGS)

# `make test`: everything but the tests marked long (about 4 min here); `make test-long` those (about 4 min);
# `make test-all` both in one run. CI (.ci/run) runs test, then test-long.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not long"

test-long: $(STAMP)
	$(BIN)/python -m pytest -q -m long

test-all: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/follow-sim bench
	$(BIN)/follow-onboard bench
	$(BIN)/follow-fleet bench

# Speed as ratios against a base commit, side by side: `make bench-compare BASE=3960bc4` (about 10 min).
BASE ?= 3960bc4
bench-compare: $(STAMP)
	$(BIN)/follow-sim bench-compare --base $(BASE)

clean:
	rm -rf $(VENV) out
