# Two commands on a fresh machine: `make test` and `make bench`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# setuptools' strict editable install: a tree of links to the source files under build/,
# which static tools can read (the default import hook they cannot follow); it is made
# anew when a file is added to or removed from a package folder. FILES lists them, and is
# rewritten only when the list changes: a folder's own time also changes when Python
# writes its __pycache__ there, which made `make bench` install again after `make test`
EDITABLE := --config-settings editable_mode=strict
PACKAGE_DIRS := solvers solvers/fd solvers/fem solvers/galerkin benchmarks benchmarks/cli \
	benchmarks/harness benchmarks/records benchmarks/timing benchmarks/checks benchmarks/execution \
	benchmarks/studies benchmarks/peers benchmarks/cases benchmarks/cases/study reports \
	reports/templates
FILES := $(VENV)/.package-files

.PHONY: test bench bench-quick report readme docs scan bench-check timing-check bench-base \
	lint install clean FORCE

$(FILES): FORCE
	@mkdir -p $(VENV)
	@find $(PACKAGE_DIRS) -maxdepth 1 -type f ! -name '*.pyc' | LC_ALL=C sort > $@.new
	@cmp -s $@.new $@ && rm $@.new || mv $@.new $@

$(STAMP): pyproject.toml $(FILES)
	@echo "make: installing the project and its test extras into $(VENV) (minutes the first time)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(EDITABLE) -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# ruff, the import layers of pyproject.toml ([tool.importlinter]), the type check of the
# installed package ([tool.mypy]; the strict editable install is the source tree's files),
# then the search for dead code ([tool.vulture])
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/mypy -p qrbench
	$(VENV)/bin/vulture

PEERS := $(VENV)/.peers

# tests and benchmarks also install the optional peer tool (its agreement tests run); where
# it cannot be installed they skip and the report says so
$(PEERS): $(STAMP)
	$(PY) -m pip install --quiet $(EDITABLE) -e '.[test,peers]' || echo "peer tool (exudyn) not installed"
	touch $(PEERS)

# pytest prints a dot per test and the share done at the end of each line; the slowest
# ten tests are listed at the end. The test files run in parallel, one worker per core, a
# file's tests together in one worker (their module fixtures built once). No test's verdict
# depends on how fast or loaded the machine is: claims about timing are `make timing-check`'s
test: lint $(PEERS)
	$(PY) -m pytest -q -n auto --dist loadfile --durations=10

bench: $(PEERS)
	$(VENV)/bin/qrbench bench --out reports/out
	$(VENV)/bin/qrbench advise --case benchmarks/cases/study/loaded.toml --tol 1e-3 \
		--budget-s 30 --out reports/out --export reports/out/advise.md
	$(PY) -m pytest -q -s benchmarks/suites -p no:cacheprovider --benchmark-only \
		--benchmark-columns=min,median,max,rounds --benchmark-json=reports/out/speed.json

bench-quick: $(PEERS)
	$(VENV)/bin/qrbench bench --quick --out reports/out/quick

# the report of every results folder there is (make bench: reports/out; bench-quick: .../quick)
report: $(STAMP)
	@found=0; for d in reports/out reports/out/quick; do \
		if [ -f $$d/results.csv ]; then $(VENV)/bin/qrbench report --out $$d || exit $$?; found=1; fi; \
	done; \
	if [ $$found = 0 ]; then echo "make report: no results yet (make bench or make bench-quick)" >&2; exit 2; fi

# the generated blocks (tables, conclusions, figures, make bench's advise example) of the
# README and the docs pages, from reports/out: make bench itself writes only there, leaving
# the checkout clean
readme: $(STAMP)
	@if [ -f reports/out/advise.md ]; then cp reports/out/advise.md reports/figures/advise.md; fi
	$(VENV)/bin/qrbench report --out reports/out --export reports/figures \
		$(addprefix --readme ,README.md $(shell grep -rl '<!-- qrbench:' docs))

DOCS := $(VENV)/.docs

$(DOCS): $(STAMP)
	$(PY) -m pip install --quiet $(EDITABLE) -e '.[test,docs]'
	touch $(DOCS)

# the documentation site into reports/out/docs (open index.html), every warning an error:
# a broken link between pages, a missing file, a docstring autodoc cannot read
docs: $(DOCS)
	$(VENV)/bin/sphinx-build -q -W --keep-going -b html docs reports/out/docs

# the frontier search against a dense scan of grid x dt (README, "Is the search right?")
scan: $(STAMP)
	$(VENV)/bin/qrbench scan --case L0 --case S0 --solver galerkin --solver fem --target 1e-3 \
		--out reports/out --export reports/figures/scan.md

# the timing gate: this tree against the base commit in benchmarks/checks/gate.toml, timed in turn
bench-check: $(STAMP)
	$(PY) -m qrbench.checks.gate

# the claims about this machine's timing (the gate's detection of a 2x slowdown under load,
# compare's silence between benches of the same code, the slowdowns' and the emulated
# machine's ratios), measured and reported with their numbers; CI runs it on its own
timing-check: $(STAMP)
	$(PY) -m qrbench.checks.claims

# record HEAD (the last landed main, when work starts) as the gate's base
bench-base: $(STAMP)
	$(PY) -m qrbench.checks.gate --record-base HEAD

clean:
	rm -rf $(VENV) reports/out .pytest_cache .benchmarks .mypy_cache
