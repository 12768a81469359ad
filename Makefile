# The README's two commands.  Each installs what is missing first (scripts/setup.sh).
.PHONY: setup demo test bench validate clean

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/fcmfem demo periodic-shear --out out/demo-periodic-shear

test: setup
	.venv/bin/python -m pytest -q -ra

bench: setup
	.venv/bin/python -m benchmarks

# LAMMPS for benchmarks/dps_lammps.py (apt-get; not needed by make test)
bench-setup: setup
	@bash scripts/setup-bench.sh

# docs/validation.md: the tests' recorded comparisons and every study (benchmarks/validate.py)
validate: setup
	.venv/bin/python benchmarks/validate.py

clean:
	rm -rf out .pytest_cache
