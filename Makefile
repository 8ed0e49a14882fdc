# avlib: the two commands are `make demo` and `make test`.
#
#   make test    create/refresh .venv if needed, check system libraries, lint (ruff, import layers), run pytest
#   make demo    same setup, then run `python -m avlib demo`
#   make lint    ruff + the import-linter layers contract (part of make test)
#   make reproduce  same setup, then `python -m avlib reproduce` (the paper end to end; REPRODUCE_ARGS=--smoke)
#   make bench   same setup, then run every benchmarks/*.py
#   make clean   remove caches (never results/ or figures/)
#   make venv    (internal) create or refresh .venv from environment.txt + pyproject.toml
#   make sysdeps (internal) make sure open3d's system library libusb-1.0-0 is installed
#
# Variables: PYTHON (interpreter that creates the venv, default python3),
#            PYTEST_ARGS (extra pytest arguments, e.g. PYTEST_ARGS="-m 'not slow' -x"),
#            AVLIB_YCB_ROOT (YCB root; defaults to ../shared/ycb when that folder exists).

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
.PHONY: help venv sysdeps lint test demo reproduce bench clean distclean

PYTHON      ?= python3
VENV        := .venv
PY          := $(VENV)/bin/python
PIP_VERSION := 26.3
STAMP       := $(VENV)/.env-stamp
# the venv is stale when this hash differs from the one recorded in $(STAMP)
ENV_HASH    := $(shell cat environment.txt pyproject.toml | sha256sum | cut -d' ' -f1)
PYTEST_ARGS ?=
# pip on these machines warns once per package about a missing local index folder: drop that noise
PIP_QUIET   := { grep -v 'is ignored: it is neither a file nor a directory' || true; }

# Default YCB root: ../shared/ycb when it exists and AVLIB_YCB_ROOT is not set already.
ifeq ($(origin AVLIB_YCB_ROOT),undefined)
  ifneq ($(wildcard $(CURDIR)/../shared/ycb/.),)
    export AVLIB_YCB_ROOT := $(realpath $(CURDIR)/../shared/ycb)
  endif
endif
export MPLBACKEND ?= Agg

help:
	@sed -n '2,15p' Makefile | sed 's/^# \{0,1\}//'

# ---------------------------------------------------------------------------------------------
venv:
	@if [ -x "$(PY)" ] && "$(PY)" -c 'import sys' >/dev/null 2>&1; then \
	    if [ "$$(cat $(STAMP) 2>/dev/null)" = "$(ENV_HASH)" ]; then \
	        echo "==> venv: $(VENV) is up to date with environment.txt + pyproject.toml"; exit 0; \
	    fi; \
	    echo "==> venv: $(VENV) is stale (environment.txt or pyproject.toml changed): updating it in place"; \
	elif [ -e "$(VENV)" ]; then \
	    echo "==> venv: $(VENV) exists but its python is missing or broken: recreating it"; \
	    $(PYTHON) -m venv --clear $(VENV); \
	else \
	    echo "==> venv: creating $(VENV) with $$($(PYTHON) -V 2>&1) ($$(command -v $(PYTHON)))"; \
	    $(PYTHON) -m venv $(VENV); \
	fi; \
	rm -f $(STAMP); \
	echo "==> venv: pip install pip==$(PIP_VERSION)"; \
	$(PY) -m pip install -q --progress-bar off "pip==$(PIP_VERSION)" 2>&1 | $(PIP_QUIET); \
	echo "==> venv: pip install -r environment.txt (the first time this takes several minutes)"; \
	$(PY) -m pip install -q --progress-bar off -r environment.txt 2>&1 | $(PIP_QUIET); \
	echo "==> venv: pip install -e . --no-deps"; \
	$(PY) -m pip install -q --progress-bar off -e . --no-deps 2>&1 | $(PIP_QUIET); \
	echo "$(ENV_HASH)" > $(STAMP); \
	echo "==> venv: ready ($$($(PY) -V), torch $$($(PY) -c 'import importlib.metadata as m; print(m.version("torch"))' 2>/dev/null || echo '<not installed>'))"

# open3d's shared library links against libusb-1.0, which minimal Debian images lack.
sysdeps:
	@libs=$$( { ldconfig -p || /sbin/ldconfig -p; } 2>/dev/null || true); \
	if grep -q 'libusb-1\.0\.so' <<<"$$libs"; then \
	    echo "==> sysdeps: libusb-1.0 present"; \
	elif [ "$$(id -u)" = 0 ]; then \
	    echo "==> sysdeps: installing libusb-1.0-0 (needed by open3d) with apt-get"; \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 </dev/null; \
	else \
	    echo "ERROR: open3d needs libusb-1.0-0: run \`sudo apt-get install -y libusb-1.0-0\`" >&2; \
	    exit 1; \
	fi

# ---------------------------------------------------------------------------------------------
lint: venv
	@echo "==> lint: ruff check (pyflakes, isort, bugbear)"
	@$(VENV)/bin/ruff check avlib tests benchmarks notebooks
	@echo "==> lint: lint-imports (the layers contract in pyproject.toml)"
	@$(VENV)/bin/lint-imports --no-cache | sed -n '/^Contracts/,$$p'

test: venv sysdeps lint
	@echo "==> test: AVLIB_YCB_ROOT=$${AVLIB_YCB_ROOT:-<unset: YCB tests are skipped>}"
	@echo "==> test: $(PY) -m pytest -q $(PYTEST_ARGS)"
	@rc=0; $(PY) -m pytest -q $(PYTEST_ARGS) || rc=$$?; \
	if [ $$rc -eq 5 ]; then \
	    echo "==> test: note: no tests collected (pytest exit code 5), treated as success"; exit 0; \
	fi; \
	if [ $$rc -ne 0 ]; then echo "==> test: FAILED (pytest exit code $$rc)" >&2; fi; \
	exit $$rc

demo: venv sysdeps
	@echo "==> demo: AVLIB_YCB_ROOT=$${AVLIB_YCB_ROOT:-<unset: procedural objects only>}"
	@echo "==> demo: $(PY) -m avlib demo"
	@$(PY) -m avlib demo

# The paper end to end at full size (hours; resumable: rerun to continue). REPRODUCE_ARGS, e.g. "--smoke"
# or "--out DIR" (a fresh run outside the committed folders).
REPRODUCE_ARGS ?=
reproduce: venv sysdeps
	@echo "==> reproduce: $(PY) -m avlib reproduce $(REPRODUCE_ARGS)"
	@$(PY) -m avlib reproduce $(REPRODUCE_ARGS)

bench: venv sysdeps
	@shopt -s nullglob; files=(benchmarks/*.py); failed=(); \
	if [ $${#files[@]} -eq 0 ]; then echo "==> bench: no benchmarks/*.py to run"; exit 0; fi; \
	for f in "$${files[@]}"; do \
	    echo "==> bench: $(PY) $$f"; \
	    $(PY) "$$f" || failed+=("$$f"); \
	done; \
	if [ $${#failed[@]} -ne 0 ]; then echo "==> bench: FAILED: $${failed[*]}" >&2; exit 1; fi; \
	echo "==> bench: all $${#files[@]} scripts ran"

# ---------------------------------------------------------------------------------------------
# Caches only: results/ and figures/ keep everything except their tmp* scratch files.
clean:
	@echo "==> clean: removing caches"
	find . -path ./$(VENV) -prune -o -type d \( -name __pycache__ -o -name .ipynb_checkpoints \) -print0 | xargs -0 rm -rf
	rm -rf .pytest_cache .hypothesis build dist *.egg-info assets/procedural
	rm -rf results/tmp* figures/tmp*

# clean + the virtual environment
distclean: clean
	rm -rf $(VENV)
