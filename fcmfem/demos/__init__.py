"""Bundled demos: literate scripts that are documentation, tests (``--smoke``) and examples.

Each module defines ``NAME`` and ``run(out: Path, smoke: bool = False, overrides: list[str] = ())``
and ends with a physics assertion.  ``fcmfem demo NAME`` runs one; each also runs as a plain
script (``python -m fcmfem.demos.periodic_shear --smoke``).  They ship inside the package, so an
installed wheel has them too.
"""
