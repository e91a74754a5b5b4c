# The two quick-start commands of the README: `make app` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[dev]'
	touch $(STAMP)

.PHONY: setup app test
setup: $(STAMP)

app: $(STAMP)
	$(VENV)/bin/python -m app

test: $(STAMP)
	$(VENV)/bin/python -m pytest
