# viewsel_ros: `make demo` runs the main job end to end, `make test` runs the test suite.
# Both build .venv from nothing first (ROS 2 Jazzy wheels from PyPI, the pinned dependencies).
# `make test-noble` runs the suite on the second tested platform, Ubuntu 24.04 Noble: Python 3.12
# and Noble's apt versions of numpy, scipy, scikit-learn, OpenCV and PyYAML (requirements/noble.txt)
# in .venv-noble. PY312=/path/to/python3.12 chooses the interpreter (default: python3.12 on PATH,
# then the newest pyenv 3.12).
PY ?= python3
PY312 ?=
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.viewsel-installed
PYTEST_ARGS ?=

.PHONY: venv test demo bench clean venv-noble test-noble

NOBLE_VENV := .venv-noble
NOBLE_BIN := $(NOBLE_VENV)/bin
NOBLE_STAMP := $(NOBLE_VENV)/.viewsel-installed
NOBLE_REQS := requirements/noble.txt requirements/ros-wheels.txt requirements/test.txt requirements/sim.txt

$(STAMP): requirements.txt $(filter-out requirements/noble.txt,$(wildcard requirements/*.txt)) setup.py setup.cfg package.xml $(wildcard viewsel_ros/learn/*.c viewsel_ros/learn/*.h)
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip==26.3" "setuptools==69.5.1" "wheel==0.48.0"
	$(BIN)/python -m pip install -q -r requirements.txt
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	touch $(VENV)/COLCON_IGNORE $(STAMP)

venv: $(STAMP)

# The first working Python 3.12 of: $(PY312), python3.12 on PATH, pyenv's 3.12.x (newest first).
# A candidate counts only if it runs and is 3.12 (a pyenv shim for a version not selected fails).
find_py312 = for c in $(if $(PY312),"$(PY312)",python3.12 \
	$$(ls -d "$$(pyenv root 2>/dev/null || echo $$HOME/.pyenv)"/versions/3.12*/bin/python3.12 2>/dev/null | sort -rV)); do \
	  if "$$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1; then py="$$c"; break; fi; \
	done

$(NOBLE_STAMP): $(NOBLE_REQS) setup.py setup.cfg package.xml $(wildcard viewsel_ros/learn/*.c viewsel_ros/learn/*.h)
	@py=; $(find_py312); \
	if [ -z "$$py" ]; then \
	  echo "make venv-noble: no Python 3.12 found ($(if $(PY312),PY312=$(PY312) is not a working Python 3.12,tried python3.12 on PATH and pyenv's versions/3.12*)); install one (e.g. 'pyenv install 3.12') or run 'make test-noble PY312=/path/to/python3.12'" >&2; \
	  exit 1; \
	fi; \
	echo "$$py -m venv $(NOBLE_VENV)  ($$("$$py" --version))"; \
	"$$py" -m venv $(NOBLE_VENV)
	$(NOBLE_BIN)/python -m pip install -q --upgrade "pip==26.3" "setuptools==69.5.1" "wheel==0.48.0"
	$(NOBLE_BIN)/python -m pip install -q -r requirements/noble.txt
	$(NOBLE_BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	$(NOBLE_BIN)/python -m pip check
	touch $(NOBLE_VENV)/COLCON_IGNORE $(NOBLE_STAMP)

venv-noble: $(NOBLE_STAMP)

test: venv
	$(BIN)/python -m pytest test $(PYTEST_ARGS)

test-noble: venv-noble
	$(NOBLE_BIN)/python -m pytest test $(PYTEST_ARGS)

demo: venv
	$(BIN)/viewsel demo $(DEMO_ARGS)

bench: venv
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(NOBLE_VENV) build install log .pytest_cache viewsel_ros/learn/*.so
