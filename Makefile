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

.PHONY: demo test bench clean lava-env

$(STAMP): requirements.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(VENV)/bin/snn-compile pinball_model/pinball.yaml --summary
	$(VENV)/bin/snn-pinball loop --backend torch --regime binary --episodes 5 --max-sim-s 90 --out demo_game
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

test: $(STAMP) lava-env
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/speed.py --json benchmarks/results/speed.json
	$(PY) benchmarks/scaling.py --out benchmarks/results/scaling

clean:
	rm -rf $(VENV) $(LAVA) .pytest_cache deploy demo_game reproduction
