# The README's commands. `make demo` and `make test` set everything up first.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
EXTRAS ?= hf,serve,ray,video,dev
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 chromium
DEMO_OUT ?= runs/demo

.PHONY: setup system-packages demo test lint bench mutation clean

setup: system-packages $(VENV)/.installed

# Debian packages: EGL + Mesa for headless rendering, Chromium for the report test.
system-packages:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing system packages: $$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "plugnav needs these system packages; run:  sudo apt-get install -y $$missing"; exit 1; \
	  fi; \
	fi

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[$(EXTRAS)]'
	touch $@

demo: setup
	$(BIN)/plugnav demo --out $(DEMO_OUT)

lint: setup
	$(BIN)/ruff check src tests tools
	$(BIN)/ruff format --check src tests tools
	$(BIN)/lint-imports

test: lint
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/plugnav bench

# Mutation testing of the modules that decide results ([tool.mutmut] in pyproject.toml; docs/testing.md).
# Not part of `make test`: about 10 minutes on 2 cores with one worker. Always from scratch, so the scores
# printed are those of the tree as it is. MUTATION_JOBS=2 runs two mutants at a time.
MUTATION_JOBS ?= 1
mutation: setup
	rm -rf mutants && mkdir mutants
	@echo "mutmut run (log: mutants/run.log) ..."
	@PLUGNAV_HYPOTHESIS_PROFILE=mutation nice -n 10 $(BIN)/mutmut run --max-children $(MUTATION_JOBS) > mutants/run.log 2>&1 \
	  || { tail -n 40 mutants/run.log; exit 1; }
	$(BIN)/python tools/mutation_scores.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis .import_linter_cache mutants
