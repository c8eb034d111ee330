# Robot juggler: every target does its own set-up on a fresh Debian machine with python3 and make.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(abspath $(VENV))/bin
STAMP := $(VENV)/.installed
# The Foxglove protocol client of the bridge test (npm: @foxglove/ws-protocol), pinned by its lock.
CLIENT := test/foxglove_client
CLIENT_STAMP := $(CLIENT)/node_modules/.package-lock.json

# DDS stays on loopback, and every make invocation gets its own domain (0-101) unless one is given.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ifndef ROS_DOMAIN_ID
ROS_DOMAIN_ID := $(shell $(PYTHON) -c "import os, random; print(random.Random(os.getpid()).randrange(1, 100))")
endif
export ROS_DOMAIN_ID
# The ROS 2 wheels install message definitions under the venv's share/: let ament_index find them.
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export MPLBACKEND := Agg
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: all venv demo test bench lint clean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

$(CLIENT_STAMP): $(CLIENT)/package.json $(CLIENT)/package-lock.json
	cd $(CLIENT) && npm ci --no-audit --no-fund --loglevel=error

venv: $(STAMP) $(CLIENT_STAMP)

demo: $(STAMP)
	$(BIN)/juggler demo --out demo_output

# One pytest worker per core this make may use (nproc follows taskset): the tests that start
# nodes (marked `ros`) all run in one worker, one after another; the in-process tests run
# beside them (test/conftest.py).
JOBS ?= $(shell nproc)

test: $(STAMP) $(CLIENT_STAMP)
	$(BIN)/ruff check src test bench
	$(BIN)/python -m pytest -q --durations=15 -n $(JOBS) --dist loadgroup test

bench: $(STAMP)
	$(BIN)/python bench/run.py --out bench/results

lint: $(STAMP)
	$(BIN)/ruff check src test bench
	$(BIN)/ruff format --check src test bench

clean:
	rm -rf $(VENV) build install log demo_output
