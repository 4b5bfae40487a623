# Two entry points: `make bench` (the main job) and `make test`.
# Both create .venv if missing and install the project into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: bench test lint format speed clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# The CPU build of torch lies on this machine's disk; an unpinned torch
	# would pull a multi-GB CUDA build, so pin it before anything asks for torch.
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[dev,rl,plots,zoo,ray,perf,video,data]"
	touch $(STAMP)

bench: $(STAMP)
	$(PY) -m baselines.cli paper --out results/paper --executor process --workers 2
	$(PY) -m baselines.cli compare --out results/compare --executor process --workers 2

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy
	# Two workers, one per core; the Ray tests share one (xdist_group "ray").
	$(PY) -m pytest -q -n 2 --dist loadgroup

speed: $(STAMP)
	$(PY) -m baselines.cli perf --out results/perf

lint: $(STAMP)
	$(PY) -m ruff check .

format: $(STAMP)
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
