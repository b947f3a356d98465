# flexarm: the two set-up commands are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test install bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --no-compile -e '.[test]'
	@# the packages' bytecode on every core (pip compiles it on one), without their own test suites
	$(PY) -m compileall -q -j 0 -x '/tests?/' "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" > /dev/null
	$(PY) -m flexarm.precompile
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	MPLBACKEND=Agg $(PY) -m flexarm.main

test: $(STAMP)
	@# (a no-op in ~5 s when the cache is fresh; after an edit of a compiled source, the compiling on both cores)
	$(PY) -m flexarm.precompile
	MPLBACKEND=Agg $(PY) -m pytest -q -n auto --dist loadfile --no-loadscope-reorder

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/run.py $(BENCH_ARGS)
	MPLBACKEND=Agg $(PY) benchmarks/defaults.py $(BENCH_ARGS)
	MPLBACKEND=Agg $(PY) benchmarks/optimal_control.py
	MPLBACKEND=Agg $(PY) benchmarks/envs.py

clean:
	rm -rf $(VENV) out build src/*.egg-info
	find src -name "*.nbi" -delete -o -name "*.nbc" -delete
