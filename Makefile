# eyesky: `make demo` builds .venv and runs the demo; `make test` runs the whole test suite.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: env demo test lint format bench clean

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	# trackeval 1.3.0 declares opencv-python (the GUI build), which would overwrite the
	# headless cv2 we pin; it only imports cv2 for segmentation metrics, so skip its deps.
	$(BIN)/pip install --quiet --no-deps trackeval==1.3.0
	# The tracking benchmark's baselines (ByteTrack, OC-SORT): trackers pulls supervision,
	# which declares opencv-python too; their pure-Python needs are listed one by one.
	$(BIN)/pip install --quiet --no-deps trackers==2.6.1 supervision==0.31.3 pydeprecate==0.13.0 \
		rich==15.0.0 markdown-it-py==4.3.0 mdurl==0.1.2 defusedxml==0.7.1
	touch $(STAMP)

env: $(STAMP)

demo: env
	$(BIN)/eyesky demo

test: env
	$(BIN)/pytest -q

lint: env
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: env
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: env
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .mypy_cache
