# The two commands of the README. Each sets everything up first (scripts/setup.sh is idempotent).
.PHONY: setup demo test test-slow bench lint

setup:
	@bash scripts/setup.sh

# The main job on the embedded default: render a small synthetic RGB-D dataset and its contact sheet.
demo: setup
	.venv/bin/shapo synth --out out/demo --frames 8 --seed 0 --overwrite
	@echo "outputs: out/demo (NOCS layout, pose JSON per frame), contact sheet: out/demo/contact_sheet.png"

# The whole default test suite (slow quality tests are behind the `slow` marker: make test-slow).
test: setup
	.venv/bin/python -m pytest

test-slow: setup
	.venv/bin/python -m pytest -m slow

bench: setup
	.venv/bin/python benchmarks/bench_synth.py

lint: setup
	.venv/bin/ruff check src tests benchmarks && .venv/bin/ruff format --check src tests benchmarks
