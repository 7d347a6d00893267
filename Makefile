# Entry points. Each one creates .venv and installs the project when needed,
# so that on a fresh clone `make test` (or `make demo`) is the only step.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test bench bench-pypot bench-loop lint docs figures clean

$(STAMP): pyproject.toml setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python scripts/demo.py

test: $(STAMP)
	@scripts/ensure-chromium.sh
	@scripts/ensure-docker.sh
	$(PY) -m pytest --durations=25

# BENCH_PYPOT=1 make bench also installs pypot (its own venv, cached) for bench_pypot's column
bench: $(STAMP)
	$(PY) -m bench

# the Avatar's REST beside pypot's dummy Poppy Torso, pypot installed first when missing
bench-pypot: $(STAMP)
	$(PY) -m bench.bench_pypot --install

# the control loop's period and telemetry gaps while the web side is saturated
bench-loop: $(STAMP)
	$(PY) -m bench.bench_loop

# the reference in docs/ (mkdocs.yml) into out/site/, with the Avatar's OpenAPI schema
# written from the code first
docs: $(STAMP)
	$(PY) scripts/write_openapi.py
	$(VENV)/bin/mkdocs build --strict

# the paper's Figures 3, 5 and 6A with the network of eq 15 (docs/figures.md); slow
figures: $(STAMP)
	$(VENV)/bin/brain figures --out out/figures

lint: $(STAMP)
	$(VENV)/bin/ruff check protocol server brain tests bench scripts
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
