# The two commands of the README. Both build .venv from the project's own files.
#
# What `make test` installs is locked: constraints.txt pins every package (the tools the checks run
# are also pinned exactly in pyproject.toml's `test` extra), so a commit that passed passes again
# whatever PyPI released since. `make lock` upgrades the lock on purpose; review and commit it.
# The library's own ranges for users (pyproject.toml `dependencies`) stay ranges.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := constraints.txt
# PIP_CONSTRAINT also reaches the environment pip builds the project in
PIP_LOCKED := PIP_CONSTRAINT=$(abspath $(LOCK)) $(PY) -m pip install --quiet --disable-pip-version-check

.PHONY: demo test bench lock clean

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PIP_LOCKED) pip
	$(PIP_LOCKED) -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/epipolar demo -o demo-output

# Lint and types first (seconds), then the tests on both cores (pytest-xdist; tests that share a
# module's fixtures stay in one worker). Nothing here installs system packages: the browser tests
# skip, saying why, where Debian's chromium and chromium-driver are missing (.ci/run installs them).
test: $(STAMP)
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/mypy
	$(PY) -m pytest -q -n 2 --dist loadfile

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/run.py --out BENCHMARKS.md

# Resolve everything `make test` installs afresh, newest releases within pyproject.toml's ranges,
# in a scratch environment, and write the pins to constraints.txt. The venv is rebuilt on next use.
lock:
	rm -rf $(VENV).lock
	$(PYTHON) -m venv $(VENV).lock
	$(VENV).lock/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(VENV).lock/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	{ echo "# What 'make test' installs, pinned. Made by 'make lock' on $$(date -u +%F) with $$($(VENV).lock/bin/python -V)."; \
	  echo "# Upgrade on purpose: make lock, then make test, then commit this file."; \
	  $(VENV).lock/bin/python -m pip freeze --all --exclude-editable | grep -viE '^(setuptools|wheel)=='; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf $(VENV).lock
	@echo "wrote $(LOCK): $$(grep -c '==' $(LOCK)) pins"

clean:
	rm -rf $(VENV) $(VENV).lock demo-output bench/out
