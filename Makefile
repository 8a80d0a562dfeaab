# Two commands do everything on a fresh machine:
#   make demo   create .venv, install, run the main job on the embedded default mission
#   make test   create .venv if missing, install, run the whole test suite
# Other targets: lint, bench, clean.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean venv

venv: $(STAMP)

# torch is installed first, pinned, so no resolver ever reaches for a CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $(STAMP)

# The main job on the embedded default: the construction-site mission flown on the
# simulated world (PX4-compatible vehicle over UDP, quadruped agent over HTTP) at 20x.
demo: $(STAMP)
	$(VENV)/bin/coglance validate missions/*/
	$(VENV)/bin/coglance run missions/construction-site --speedup 20

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .mypy_cache
