# The two commands of the README: `make demo` and `make test`.
# Both create .venv when it is missing and install what is needed.

.PHONY: demo test bench lint clean

demo:
	@bash scripts/setup-env.sh ""
	.venv/bin/liverplan demo --out demo-output --force

test:
	@bash scripts/setup-env.sh test
	@bash scripts/run-tests.sh

bench:
	@bash scripts/setup-env.sh test
	VTK_SMP_BACKEND_IN_USE=STDThread .venv/bin/python benchmarks/run.py

lint:
	@bash scripts/setup-env.sh test
	.venv/bin/ruff check .

clean:
	rm -rf .venv demo-output .pytest_cache .ruff_cache
