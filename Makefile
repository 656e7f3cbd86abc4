# mcsip entry points. Each target installs what it needs into .venv (Python >= 3.11 is the only prerequisite).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SCENARIO ?= sit_on_chair
export MUJOCO_GL ?= egl

.PHONY: install run test test-slow bench model view clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)  ## create .venv and install the project with its pinned dependencies

run: $(STAMP)      ## the default scenario through every stage
	$(VENV)/bin/mcsip run $(SCENARIO)

test: $(STAMP)     ## the test suite (slow full-size runs excluded)
	$(PY) -m pytest -q

test-slow: $(STAMP)  ## only the slow, full-size tests
	$(PY) -m pytest -q -m slow

bench: $(STAMP)    ## every benchmark, saved to runs/bench.json
	$(VENV)/bin/mcsip bench --out runs/bench.json

model: $(STAMP)    ## write the HRP-2 URDF and MJCF to build/hrp2/
	$(VENV)/bin/mcsip model hrp2 --out build/hrp2

view: $(STAMP)     ## open the plan-vs-simulation recording in the Rerun viewer (needs a display)
	$(VENV)/bin/rerun runs/$(SCENARIO)/compare/plan_vs_sim.rrd

clean:             ## remove runs, build outputs and the virtualenv
	rm -rf runs build $(VENV) *.egg-info .pytest_cache
