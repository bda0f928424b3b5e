# The two commands of the README. Each sets everything up first (scripts/setup.sh is idempotent).
.PHONY: setup demo test test-slow bench lint

setup:
	@bash scripts/setup.sh

# The main job on the embedded default: the whole pipeline (shipped detector + prior) on an example capture.
EX := examples/captures/real275_640x480
demo: setup
	.venv/bin/shapo infer $(EX)/color.jpg --depth $(EX)/depth.png --intrinsics $(EX)/intrinsics.yaml --out out/demo
	@echo "outputs: out/demo/real275_640x480/ (poses.json, meshes/, scene.glb, overlay.png, mask.png)"

# The whole default test suite (slow quality tests are behind the `slow` marker: make test-slow).
test: setup
	.venv/bin/python -m pytest

test-slow: setup
	.venv/bin/python -m pytest -m slow

bench: setup
	.venv/bin/python benchmarks/bench_synth.py

lint: setup
	.venv/bin/ruff check src tests benchmarks && .venv/bin/ruff format --check src tests benchmarks
