# Every target sets itself up on a fresh clone: .venv, the package (editable) and its test extra.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

FMUS   := fmus/ACMSPlant.fmu fmus/ACMSController.fmu fmus/ACMSReference.fmu fmus/ACMS.ssp
SOURCES := $(shell find acms_fmu -name '*.py' -o -name '*.toml')

.PHONY: demo test check bench fmus install clean docs

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,docs]'
	touch $(STAMP)

install: $(STAMP)

# MAVProxy for tests/test_mavproxy.py, in an environment of its own (see the requirements file)
MAVPROXY_VENV  := .venv-mavproxy
MAVPROXY_STAMP := $(MAVPROXY_VENV)/.installed-stamp
$(MAVPROXY_STAMP): tests/mavproxy-requirements.txt
	test -x $(MAVPROXY_VENV)/bin/python || $(PYTHON) -m venv $(MAVPROXY_VENV)
	timeout 300 $(MAVPROXY_VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r tests/mavproxy-requirements.txt
	touch $@

$(FMUS) &: $(STAMP) $(SOURCES)
	$(BIN)/acms build-fmus --out fmus

fmus: $(FMUS)

# the paper's helix through the three FMUs under the fmpy master, into out/cosim-helix (a fresh
# out/cosim-helix-2, -3, ... when an earlier demo is there: it prints where)
demo: $(FMUS)
	$(BIN)/acms cosim helix --fmus fmus

# test processes (pytest-xdist): one per core of the 2-core machine the suite is sized for;
# a module's tests stay in one process (--dist loadfile), so its fixtures are made once
JOBS ?= 2

# the full suite, what CI runs; the slowest tests are listed at the end
test: $(STAMP) $(MAVPROXY_STAMP)
	$(BIN)/python -m pytest -q -n $(JOBS) --dist loadfile --durations=15 -m "not px4"
	$(BIN)/python -m pytest -q --durations=5 -m px4  # real PX4 in lockstep: alone on the machine

# the fast tier for the edit-test loop: no slow, real-PX4 or browser tests (tests/conftest.py)
check: $(STAMP)
	$(BIN)/python -m pytest -q -x -n $(JOBS) --dist loadfile --durations=15 -m "not slow and not px4 and not browser"

# the documentation site into $(OUT)/docs (open $(OUT)/docs/index.html): the generated tables must
# be current (python docs/generate.py rewrites them), warnings are errors and every
# cross-reference must resolve, as in tests/test_docs.py
docs: $(STAMP)
	$(BIN)/python docs/generate.py --check
	$(BIN)/python -m sphinx -W --keep-going -n -q -b html docs $(OUT)/docs

bench: $(FMUS)
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_cosim.py
	$(BIN)/python benchmarks/bench_bridge.py
	$(BIN)/python benchmarks/bench_startup.py --fmus fmus
	$(BIN)/python benchmarks/bench_campaign.py

clean:
	rm -rf $(OUT) .pytest_cache
	find . -name __pycache__ -not -path './$(VENV)/*' -exec rm -rf {} +
