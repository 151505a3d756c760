# The two commands the README opens with: `make demo` and `make test`.
# Each creates or updates the virtual environment at .venv itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ISOMME_VENV := .venv-pyisomme
ISOMME_STAMP := $(ISOMME_VENV)/.installed

.PHONY: venv demo test bench clean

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

demo: venv
	@$(BIN)/python -m rollover_kinematics demo --out out/demo

test: venv $(ISOMME_STAMP)
	@ROLLOVER_PYISOMME_PYTHON=$(CURDIR)/$(ISOMME_VENV)/bin/python $(BIN)/python -m pytest -q test

bench: venv
	@$(BIN)/python bench/offline.py

clean:
	rm -rf out build install log
