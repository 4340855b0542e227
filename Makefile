# Two commands for a fresh machine (see README):
#   make demo   set everything up, then run the main job on built-in defaults
#   make test   set everything up, then lint, type-check and run the tests
.PHONY: setup demo test bench clean
setup:
	bash scripts/setup.sh
demo: setup
	bash -c 'source scripts/env.sh && shimmy demo'
test: setup
	bash scripts/test.sh
bench: setup
	bash -c 'source scripts/env.sh && python benchmarks/bench_core.py && python benchmarks/bench_nodes.py && python benchmarks/bench_recorder.py && python benchmarks/bench_bifurcation.py'
clean:
	rm -rf build install log out
