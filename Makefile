# Two entry points for a fresh clone: `make run` and `make test`.
# Both create .venv with the first python3.11 / python3 found, if it does not exist yet.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,sim,cad]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/pipeline run -o out

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/projection.py
	$(BIN)/python benchmarks/parts.py
	$(BIN)/python benchmarks/criticalpoints.py
	$(BIN)/python benchmarks/contacts.py
	$(BIN)/python benchmarks/revolution.py
	$(BIN)/python benchmarks/schedule.py
	$(BIN)/python benchmarks/simulate.py
	$(BIN)/python benchmarks/errors.py
	$(BIN)/python benchmarks/report.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
