# The two commands the README opens with: `make demo` and `make test`.
# Each creates or updates the virtual environment at .venv itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ISOMME_VENV := .venv-pyisomme
ISOMME_STAMP := $(ISOMME_VENV)/.installed
# Readers nobody here wrote, for the tests: Foxglove's npm packages and a browser.
JS_DIR := test/js
JS_STAMP := $(JS_DIR)/node_modules/.installed

.PHONY: venv demo test bench clean js chromium

venv: $(STAMP)

$(STAMP): setup.py requirements-ros.txt requirements-dev.txt package.xml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@echo "installing into $(VENV) (log: $(VENV)/pip.log)"
	@$(BIN)/python -m pip install -q --upgrade pip > $(VENV)/pip.log 2>&1 || (cat $(VENV)/pip.log; exit 1)
	@$(BIN)/python -m pip install -q -r requirements-ros.txt -r requirements-dev.txt -e . >> $(VENV)/pip.log 2>&1 || (cat $(VENV)/pip.log; exit 1)
	@touch $(STAMP)

$(ISOMME_STAMP): requirements-pyisomme.txt
	@test -x $(ISOMME_VENV)/bin/python || $(PYTHON) -m venv $(ISOMME_VENV)
	@echo "installing pyisomme into $(ISOMME_VENV) (log: $(ISOMME_VENV)/pip.log)"
	@$(ISOMME_VENV)/bin/python -m pip install -q -r requirements-pyisomme.txt > $(ISOMME_VENV)/pip.log 2>&1 || (cat $(ISOMME_VENV)/pip.log; exit 1)
	@touch $(ISOMME_STAMP)

# npm packages of test/js (package-lock.json); without npm the tests that need them skip.
js: $(JS_STAMP)

$(JS_STAMP): $(JS_DIR)/package.json $(JS_DIR)/package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
	  echo "installing the npm packages of $(JS_DIR) (log: $(JS_DIR)/npm.log)"; \
	  (cd $(JS_DIR) && npm ci --no-audit --no-fund) > $(JS_DIR)/npm.log 2>&1 \
	    || { cat $(JS_DIR)/npm.log; exit 1; }; \
	  touch $@; \
	else \
	  echo "npm not found: the tests that need Foxglove's readers or a browser will be skipped"; \
	fi

# Debian's chromium for test/test_report_browser.py (apt, as root); else that test skips.
chromium:
	@if command -v chromium >/dev/null 2>&1 || test -x /usr/lib/chromium/chromium; then \
	  :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing Debian's chromium (log: $(JS_DIR)/apt.log)"; \
	  { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium; } \
	    > $(JS_DIR)/apt.log 2>&1 || { tail -n 30 $(JS_DIR)/apt.log; exit 1; }; \
	else \
	  echo "chromium not found and not root (apt needs root): test_report_browser will be skipped"; \
	fi

demo: venv
	@$(BIN)/python -m rollover_kinematics demo --out out/demo

# Two pytest-xdist workers: one runs the `ros` tests (one ROS graph at a time), the other
# the rest, a module at a time (test/conftest.py groups them for --dist loadgroup).
# `pytest -m "not ros"` runs the tests that need no ROS 2, `-m "not slow"` the quick ones.
PYTEST_ARGS ?= -n 2 --dist loadgroup
test: venv $(ISOMME_STAMP) $(JS_STAMP) chromium
	@ROLLOVER_PYISOMME_PYTHON=$(CURDIR)/$(ISOMME_VENV)/bin/python $(BIN)/python -m pytest -q $(PYTEST_ARGS) test

bench: venv
	@$(BIN)/python bench/offline.py

clean:
	rm -rf out build install log
