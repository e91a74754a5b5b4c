# The two quick-start commands of the README: `make app` and `make test`; `make check` (the fast
# tier), `make lint` and `make bench`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed

# The core compiles into build/ against the build requirements installed in .venv (no build
# isolation): a change to core/ then recompiles only what changed, and the tests build the C++
# example (examples/) and the wheel in the same tree.
INSTALL := $(VENV)/bin/pip install --quiet --no-build-isolation -Cbuild-dir=build

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/python -c 'import tomllib; print(*tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"], sep="\n")' \
		> $(VENV)/build-requirements.txt
	$(VENV)/bin/pip install --quiet -r $(VENV)/build-requirements.txt 'cmake>=3.22' ninja
	$(INSTALL) -e '.[dev]'
	touch $(STAMP)

# The benchmark's peers: pink in .venv (the bench extra); PlaCo, which pins an older Pinocchio
# than ours, in its own .venv-peers, which the bench runs its peer script with.
PEERS := .venv-peers
PLACO_VERSION := 0.10.2
PEERS_STAMP := $(PEERS)/.installed-placo-$(PLACO_VERSION)
BENCH_STAMP := $(VENV)/.installed-bench
BENCH_ARGS ?=

$(BENCH_STAMP): $(STAMP)
	$(INSTALL) -e '.[dev,bench]'
	touch $(BENCH_STAMP)

$(PEERS_STAMP):
	$(PYTHON) -m venv $(PEERS)
	$(PEERS)/bin/pip install --quiet --upgrade pip
	$(PEERS)/bin/pip install --quiet 'placo==$(PLACO_VERSION)'
	touch $(PEERS_STAMP)

.PHONY: setup app test check lint bench
setup: $(STAMP)

app: $(STAMP)
	$(VENV)/bin/python -m app

test: $(STAMP)
	$(VENV)/bin/python -m pytest

# The fast tier for daily work: everything but the tests marked slow, on every core (pytest-xdist;
# the whole suite stays serial: its load and live-loop tests measure the machine).
check: $(STAMP)
	$(VENV)/bin/python -m pytest -m "not slow" -n auto

# What CI runs before the tests: ruff (lint and format) on the Python, clang-format on core/.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/clang-format --dry-run --Werror core/*.cpp core/*.hpp core/terms/*.cpp core/terms/*.hpp core/python/*.cpp core/python/*.hpp core/plant/*.cpp core/plant/*.hpp examples/*.cpp

bench: $(BENCH_STAMP) $(PEERS_STAMP)
	$(VENV)/bin/python -m solver bench $(BENCH_ARGS)
