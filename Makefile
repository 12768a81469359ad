# The README's two commands.  Each installs what is missing first (scripts/setup.sh).
.PHONY: setup demo test bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/fcmfem demo periodic-shear --out out/demo-periodic-shear

test: setup
	.venv/bin/python -m pytest -q -ra

bench: setup
	.venv/bin/python -m benchmarks

clean:
	rm -rf out .pytest_cache
