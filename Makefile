# The two set-up commands of the README. Each creates/reuses .venv and installs what is missing first.
.PHONY: run test setup lint bench

setup:
	@bash scripts/setup.sh

run: setup
	.venv/bin/simval run

test: setup
	.venv/bin/python -m pytest

lint: setup
	.venv/bin/ruff check simval perception scripts tests
