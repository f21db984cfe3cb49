# Set-up lives in .venv/ at the repository root. `make test` and `make demo` make it first
# when it is missing, and are quick when it exists.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# CPU build of torch, pinned: an unpinned torch pulls a multi-GB CUDA build.
TORCH  := torch==2.13.0

.PHONY: venv test demo bench mutate mutation-table clean

venv: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check '$(TORCH)' 'setuptools<80' wheel
	$(PY) -m pip install -q --disable-pip-version-check --no-build-isolation -e '.[ros,test]'
	$(PY) -m pip install -q --disable-pip-version-check colcon-common-extensions
	touch $(STAMP)

# The tests on every core (pytest-xdist), then those marked serial (node processes at rate 1) alone.
JOBS ?= auto
test: venv
	$(PY) -m pytest -q -n $(JOBS) --dist worksteal -m "not serial" test; a=$$?; \
	$(PY) -m pytest -q -m serial test; b=$$?; \
	test $$a -eq 0 && test $$b -eq 0

demo: venv
	$(VENV)/bin/radar-lidar-calib demo --out demo_out

bench: venv
	$(PY) bench/bench_bev.py
	$(PY) bench/bench_deskew.py
	$(PY) bench/bench_odometry.py
	$(PY) bench/bench_simulate.py
	$(PY) -m pip install -q --disable-pip-version-check 'SimpleITK>=2.2'
	$(PY) bench/bench_calibrate.py

# By hand, not in CI: mutation testing of the core stages ([mutmut] in setup.cfg), then the
# per-module scores. All of them take hours on 2 cores; `make mutate MODULES="statistics register"`
# runs those modules only (results are kept in mutants/, and a rerun checks only what changed).
# `make mutation-table`: the hand-made breaks of docs/validation.md, each against its test.
MODULES ?=
mutate: venv
	$(PY) -m pip install -q --disable-pip-version-check --no-build-isolation -e '.[mutate]'
	$(VENV)/bin/mutmut run --max-children 2 $(foreach m,$(MODULES),"radar_lidar_calib.$(m)*")
	$(PY) bench/mutation_scores.py

mutation-table: venv
	$(PY) bench/mutation_table.py

clean:
	rm -rf $(VENV) build install log demo_out mutants *.egg-info
