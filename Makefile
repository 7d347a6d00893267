# Entry points. Each one creates .venv and installs the project when needed,
# so that on a fresh clone `make test` (or `make demo`) is the only step.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test bench lint clean figures

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python scripts/demo.py

test: $(STAMP)
	@scripts/ensure-chromium.sh
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) -m bench

# the paper's Figures 3, 5 and 6A with the network of eq 15 (docs/figures.md); slow
figures: $(STAMP)
	$(VENV)/bin/brain figures --out out/figures

lint: $(STAMP)
	$(VENV)/bin/ruff check protocol server brain tests bench scripts
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
