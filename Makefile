# Two entry points for a fresh machine (system Python only): `make demo`, `make test`.
PY      ?= python3
VENV    := .venv
STAMP   := $(VENV)/.installed
BIN     := $(VENV)/bin

.PHONY: demo test venv
venv: $(STAMP)
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@# setuptools warns that ./cableloop shadows the package: it is the package (editable install)
	PYTHONWARNINGS=ignore $(BIN)/python -m pip install -q -e '.[test,telemetry,foxglove,vm]'
	@# the numba kernels compiled now, so that the first run starts in about a second
	$(BIN)/cableloop warm configs/planar.toml
	@touch $@

# Main job: a HIL run on the embedded default (in-process virtual CAN, lockstep).
demo: $(STAMP)
	$(BIN)/cableloop hil configs/planar.toml --plot out/hil_planar.png

# Whole test suite (pytest on the host, then the SocketCAN lane in a VM).
test: $(STAMP)
	bash scripts/test.sh
