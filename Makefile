# Everything a fresh machine needs: `make demo` and `make test` create .venv,
# install the pinned stack (requirements.txt) and this package, then run.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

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

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/speed.py --json benchmarks/results/speed.json
	$(PY) benchmarks/scaling.py --out benchmarks/results/scaling

clean:
	rm -rf $(VENV) .pytest_cache deploy demo_game reproduction
