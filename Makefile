# The two commands of the README: `make run` (dashboard on the embedded default) and `make test`;
# `make reproduce` checks the README's figures, `make screenshot` refreshes its screenshot.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-all bench setup reproduce screenshot train-embedded
setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)

run: $(STAMP)
	$(VENV)/bin/vlalens dashboard

test: $(STAMP)
	$(VENV)/bin/ruff check core app tests benchmarks scripts
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m ''

# Rerun the README's measured tables (quick versions) and check each claim in assets/claims.yaml against
# the interval measured now; fails where one falls outside. Not part of `make test` (tens of minutes).
# One table: make reproduce ONLY=fig3
reproduce: $(STAMP)
	$(VENV)/bin/vlalens reproduce $(if $(ONLY),--only $(ONLY))

# The README's dashboard screenshot, refreshed on purpose (tests never write tracked files).
screenshot: $(STAMP)
	$(PY) scripts/screenshot.py

# Rebuild the embedded policy from scratch (scripted demos, prefix cache, expert), timed by phase;
# OUT defaults to a dir in the cache (OUT=assets/embedded replaces the shipped checkpoint).
train-embedded: $(STAMP)
	bash scripts/train_embedded.sh $(OUT)

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(PY) $$f || exit 1; done
