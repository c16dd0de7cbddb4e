# viewsel_ros: `make demo` runs the main job end to end, `make test` runs the test suite.
# Both build .venv from nothing first (ROS 2 Jazzy wheels from PyPI, the pinned dependencies).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.viewsel-installed
PYTEST_ARGS ?=

.PHONY: venv test demo bench clean

$(STAMP): requirements.txt requirements/*.txt setup.py setup.cfg package.xml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip==26.3" "setuptools==69.5.1" "wheel==0.48.0"
	$(BIN)/python -m pip install -q -r requirements.txt
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	touch $(VENV)/COLCON_IGNORE $(STAMP)

venv: $(STAMP)

test: venv
	$(BIN)/python -m pytest test $(PYTEST_ARGS)

demo: venv
	$(BIN)/viewsel demo $(DEMO_ARGS)

bench: venv
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build install log .pytest_cache
