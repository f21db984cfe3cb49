# Set-up lives in .venv/ at the repository root. `make test` and `make demo` make it first
# when it is missing, and are quick when it exists.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# CPU build of torch, pinned: an unpinned torch pulls a multi-GB CUDA build.
TORCH  := torch==2.13.0

.PHONY: venv test demo bench clean

venv: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check '$(TORCH)' 'setuptools<80' wheel
	$(PY) -m pip install -q --disable-pip-version-check --no-build-isolation -e '.[ros,test]'
	$(PY) -m pip install -q --disable-pip-version-check colcon-common-extensions
	touch $(STAMP)

test: venv
	$(PY) -m pytest -q test

demo: venv
	$(VENV)/bin/radar-lidar-calib demo --out demo_out

bench: venv
	$(PY) bench/bench_bev.py
	$(PY) bench/bench_deskew.py
	$(PY) bench/bench_odometry.py
	$(PY) bench/bench_simulate.py
	$(PY) -m pip install -q --disable-pip-version-check 'SimpleITK>=2.2'
	$(PY) bench/bench_calibrate.py

clean:
	rm -rf $(VENV) build install log demo_out *.egg-info
