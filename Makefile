# The two commands of the README. Both build .venv from the project's own files.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/epipolar demo --out demo-output

# Lint and types first (seconds), then the tests on both cores (pytest-xdist; tests that share a
# module's fixtures stay in one worker).
test: $(STAMP) browser
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/mypy
	$(PY) -m pytest -q -n 2 --dist loadfile

# The report's browser test drives Debian's chromium through chromium-driver. When either is
# missing and we are root with apt-get, install them; this never fails the run (the browser
# test then skips and says why). Where both are installed it does nothing.
browser:
	@if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing chromium and chromium-driver for the browser test (apt-get)"; \
	    { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium chromium-driver; } \
	      >$(VENV)/apt-chromium.log 2>&1 \
	      || echo "note: installing chromium failed (see $(VENV)/apt-chromium.log); the browser test will skip"; \
	  else \
	    echo "note: chromium/chromium-driver not found and cannot be installed here; the browser test will skip"; \
	  fi; \
	fi

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/run.py --out BENCHMARKS.md

clean:
	rm -rf $(VENV) demo-output bench/out
