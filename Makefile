# The two commands of the README's Quickstart, `make demo` and `make test`; the course in
# JupyterLab, `make lab` (LAB_ARGS: more options, e.g. --no-browser), and executed as a static
# HTML book in runs/book/, `make book` (UDF_FAST=1 make book: fast mode, minutes).
# The venv is (re)built only when it is missing or environment.txt changed.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed
PY := $(VENV)/bin/python

.PHONY: demo test lab book venv exercises clean-venv

$(STAMP): environment.txt pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; run 'make PYTHON=python3 ...'"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/udf demo

test: $(STAMP)
	UDF_FAST=1 $(PY) -m pytest tests notebooks --nbval-lax --nbval-current-env -p no:cacheprovider \
		--junitxml=runs/junit.xml

lab: $(STAMP)
	$(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks $(LAB_ARGS)

book: $(STAMP)
	$(PY) notebooks/make_book.py

exercises: $(STAMP)
	$(PY) notebooks/make_exercises.py

clean-venv:
	rm -rf $(VENV)
