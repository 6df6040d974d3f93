# Everything a fresh machine needs: `make demo` and `make test` create .venv,
# install the pinned stack (requirements.txt) and this package, then run.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# The Lava target runs in its own environment (Python 3.10: lava-nc 0.10.0 needs < 3.11 and numpy < 2).
# Made when a Python 3.10 is found (on PATH, else pyenv's); without one the Lava tests skip and say so.
PY310  := $(shell for c in $$(ls -d $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.10*/bin/python3.10 2>/dev/null) \
                             $$(command -v python3.10 2>/dev/null); do \
                    "$$c" -c 'import sys; assert sys.version_info[:2] == (3, 10)' 2>/dev/null && echo "$$c" && break; \
                  done)
LAVA   := .venv-lava
LAVA_STAMP := $(LAVA)/.installed

.PHONY: demo test bench clean lava-env mutants fuzz oracle fresh-venv

$(STAMP): requirements.txt requirements-nodeps.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -r requirements-nodeps.txt  # its header says why
	$(PY) -m pip install --quiet 'setuptools>=77'  # builds this package (PEP 639 licence metadata)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(VENV)/bin/snn-compile pinball_model/pinball.yaml --summary
	@echo "== like for like: the paper's loop on the paper's network, the paper's game (binary gate) =="
	$(VENV)/bin/snn-pinball loop --backend torch --regime binary --network paper --loop paper --episodes 5 \
		--max-sim-s 90 --out demo_game/paper
	@echo "== the project's best: the tracked loop on the low-latency network, the same game =="
	$(VENV)/bin/snn-pinball loop --backend torch --regime binary --network lowlatency --loop tracked --episodes 5 \
		--max-sim-s 90 --out demo_game/best --video demo_game/best/game.gif --video-s 6
	$(PY) tools/demo_summary.py demo_game/paper demo_game/best
	$(VENV)/bin/snn-pinball demo --speed 500 --plot demo_direction_selectivity.png
	$(VENV)/bin/snn-compile pinball_model/pinball.yaml --check reference,torch,torch:float32,brian2,reference:fixed --duration 300
	$(VENV)/bin/snn-compile pinball_model/pinball.yaml --target spinnaker -o deploy/pinball_spinnaker --map

$(LAVA_STAMP): requirements-lava.txt
	@if [ -n "$(PY310)" ]; then \
		$(PY310) -m venv $(LAVA) && $(LAVA)/bin/python -m pip install --quiet -r requirements-lava.txt && touch $@; \
	else \
		echo "no Python 3.10 found: the lava target and its tests are skipped (install Python 3.10, then make lava-env)"; \
	fi

lava-env: $(LAVA_STAMP)

# The wheel in empty environments: no extras (summary, reference, one-line errors for missing extras), then
# [torch,nir] (tools/fresh_venv.py; the test suite runs it too)
fresh-venv: $(STAMP)
	$(PY) tools/fresh_venv.py

# Two workers (pytest-xdist), a test file per worker at a time (module fixtures built once; the sPyNNaker
# mappings of test_spinnaker.py share one report folder); TEST_WORKERS=0 runs in this process. The slowest
# tests are named in every log: the suite keeps under 15 min on 2 cores.
TEST_WORKERS ?= 2
test: $(STAMP) lava-env
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=15

# The board-arithmetic oracle: sPyNNaker's neuron C (../shared/spinnaker_c) compiled for ARMv5TE, run under
# qemu-arm (Debian: gcc-arm-linux-gnueabi libc6-dev-armel-cross qemu-user); binaries in .cache/board_oracle.
# The tests build it themselves; `make oracle` builds it and runs 1,000 seeded cases per model against
# --precision fixed (benchmarks/results/board_oracle.md).
oracle: $(STAMP)
	$(PY) tests/spinnaker_oracle.py --build
	$(PY) benchmarks/board_oracle.py --cases 1000 --out benchmarks/results/board_oracle.md

bench: $(STAMP)
	$(PY) benchmarks/speed.py --json benchmarks/results/speed.json
	$(PY) benchmarks/scaling.py --out benchmarks/results/scaling
	$(PY) benchmarks/sim_speed.py --seconds 20
	$(PY) benchmarks/loop_profile.py --out benchmarks/results/loop_profile.md

# Mutation testing of the modules that carry the semantics ([tool.mutmut] in pyproject.toml names them and
# the fast tests), not part of CI. All mutants take many hours on 2 cores; SAMPLE=30 runs a seeded random
# 30 per module, ONLY=closed_loop.live,events.live keeps the modules whose names start so, and the report
# gives each kill rate with its 95 % interval. Kill rates and every survivor's diff:
# benchmarks/results/mutants.md (docs/mutation.md classes them). numba's JIT is off (it cannot compile
# mutmut's rewritten functions); the tests may write into mutants/, mutmut's copy of the project.
MUTANT_ENV := NUMBA_DISABLE_JIT=1 OMP_NUM_THREADS=1 SNN_COMPILE_ALLOW_CHECKOUT_WRITES=1
MUTANTS_OUT ?= benchmarks/results/mutants.md  # the ONLY=... run of docs/mutation.md wrote mutants_live_board_loaders.md
mutants: $(STAMP)
	$(PY) -m pip install --quiet -r requirements-mutants.txt
	rm -rf mutants
	[ -e shared ] || ln -s ../shared shared  # mutants/'s tests find ../shared's data here (removed after)
ifdef SAMPLE
	-$(MUTANT_ENV) $(VENV)/bin/mutmut run no-such-mutant > /dev/null 2>&1  # generates the mutants, runs none
	$(MUTANT_ENV) $(VENV)/bin/mutmut run --max-children 2 $$($(PY) tools/mutation_report.py --pick $(SAMPLE) --only "$(ONLY)")
else
	$(MUTANT_ENV) $(VENV)/bin/mutmut run --max-children 2
endif
	$(PY) tools/mutation_report.py --out $(MUTANTS_OUT)
	[ ! -L shared ] || rm shared

clean:
	rm -rf $(VENV) $(LAVA) .pytest_cache deploy demo_game reproduction mutants

# Coverage-guided fuzzing (atheris, requirements-fuzz.txt) of every parser: the YAML loader, the event-file
# readers, the NIR importer and the live-protocol parsers (tests/fuzz/); not part of CI. Each harness runs
# FUZZ_S seconds; a finding stops it and leaves its input (crash-*/oom-*) beside the harness's corpus in the
# system's temporary folder. Summary: benchmarks/results/fuzz/summary.txt (logs beside it, not committed).
FUZZ_S ?= 60
fuzz: $(STAMP)
	$(PY) -m pip install --quiet -r requirements-fuzz.txt
	@mkdir -p benchmarks/results/fuzz
	@for h in tests/fuzz/fuzz_*.py; do \
		n=$$(basename $$h .py); log=benchmarks/results/fuzz/$$n.log; \
		$(PY) $$h -max_total_time=$(FUZZ_S) -rss_limit_mb=4096 > $$log 2>&1; rc=$$?; \
		echo "$$n: exit $$rc; $$(grep -E '^Done' $$log | tail -1); $$(grep -E 'DONE|pulse' $$log | tail -1 | grep -oE 'cov: [0-9]+'); \
findings: $$(grep -cE 'ERROR: libFuzzer' $$log)"; \
	done | tee benchmarks/results/fuzz/summary.txt
