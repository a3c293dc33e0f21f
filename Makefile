# Two commands do all set-up on a fresh machine:
#   make demo   installs what is missing, starts the system and runs it
#   make test   installs what is missing, then runs the checks and the tests
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.autochem-installed

.PHONY: setup demo up certs tagger test test-all lint bench-bus clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	PYTHON=$(PYTHON) VENV=$(VENV) bash scripts/setup.sh
	touch $(STAMP)

demo: setup
	MUJOCO_GL=egl $(PY) -m services demo

up: setup
	MUJOCO_GL=egl $(PY) -m services up

# the bus's local CA and one certificate per identity, in ./certs (the launcher also creates them)
certs: setup
	$(PY) -m services.certs

# the tagger backend's weights, into ~/.cache/autochem/tagger (one CPU thread, 12-18 minutes; docs/language.md)
tagger: setup
	nice -n 15 $(PY) -m training.tagger

lint: setup
	$(PY) -m ruff check schemas services recorder models bench training tests scripts
	$(PY) -m mypy schemas services recorder models bench training scripts
	$(PY) scripts/check_wording.py

test: setup lint
	MUJOCO_GL=egl $(PY) -m pytest -q

test-all: setup
	MUJOCO_GL=egl $(PY) -m pytest -q -m ""

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
