"""The ``fcmfem`` command line (docs/contract.md): run, check, demo.

Exit codes: 0 success, 1 the run failed (the message says why), 2 invalid input (one line
per problem, printed before any work starts).  Logging: warnings by default, ``-v`` adds the
INFO detail (phases, timings), ``-vv`` debug output and tracebacks of failed runs, ``-q`` only
errors.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from pathlib import Path

from . import __version__
from .scene import SceneError, load_scene

log = logging.getLogger("fcmfem")

DEMO_DIR = Path(__file__).resolve().parent / "demos"


def demos() -> dict[str, Path]:
    """Bundled demos: NAME -> script, read without importing them (``--list`` stays instant).

    A demo is a literate script in the package ``fcmfem.demos`` defining ``NAME`` and
    ``run(out: Path, smoke: bool = False, overrides: list[str] = ()) -> dict``.
    """
    found = {}
    for path in sorted(DEMO_DIR.glob("*.py")):
        if path.name.startswith("_"):
            continue
        name = path.stem.replace("_", "-")
        for line in path.read_text().splitlines():
            if line.startswith("NAME = "):
                name = line.split("=", 1)[1].strip().strip("\"'")
                break
        found[name] = path
    return found


def load_demo(path: Path):
    """Import a bundled demo's module (``fcmfem.demos.<stem>``)."""
    return importlib.import_module(f"{__package__}.demos.{path.stem}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fcmfem", description="FCM suspensions on finite elements and FFTs; inertial DPS.")
    p.add_argument("--version", action="version", version=f"fcmfem {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="-v: INFO detail; -vv: debug")
    p.add_argument("-q", "--quiet", action="store_true", help="errors only")
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scene and write DIR/results.json")
    run.add_argument("scene", help="scene file (TOML)")
    run.add_argument("--out", help="output folder (default out/<name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value, e.g. --set solver.cells=[8,8,8]")
    run.add_argument("--resume", action="store_true", help="continue the run checkpointed in --out")

    check = sub.add_parser("check", help="validate a scene; runs and writes nothing")
    check.add_argument("scene")
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    demo = sub.add_parser("demo", help="run a bundled demo")
    demo.add_argument("name", nargs="?")
    demo.add_argument("--list", action="store_true", help="name the demos")
    demo.add_argument("--smoke", action="store_true", help="the small version the tests run")
    demo.add_argument("--out", help="output folder (default out/demo-<name>)")
    demo.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                      help="override a value of the demo's scene, e.g. --set solver.backend=fem")
    return p


def _report_invalid(problems: list[str]) -> int:
    for line in problems:
        print(f"invalid: {line}", file=sys.stderr)
    return 2


def cmd_check(args) -> int:
    try:
        scene = load_scene(args.scene, args.overrides)
        state = scene.particle_state()
    except SceneError as exc:
        return _report_invalid(exc.problems)
    print(f"{args.scene}: valid ({state.n} particles, model {scene.kind}, "
          f"{'backend ' + scene.solver['backend'] if scene.kind == 'fcm' else 'dps'})")
    return 0


def cmd_run(args) -> int:
    from .run import run_scene

    try:
        scene = load_scene(args.scene, args.overrides)
        out = Path(args.out) if args.out else Path("out") / scene.name
        if args.resume and not args.out:
            raise SceneError(["--resume needs --out DIR, the folder holding the checkpoint"])
        if args.resume and not (out / "checkpoint.npz").is_file():
            raise SceneError([f"--resume: no checkpoint in {out} (expected {out / 'checkpoint.npz'})"])
        scene.particle_state()  # placement and overlap checks before any work
    except SceneError as exc:
        return _report_invalid(exc.problems)
    try:
        results = run_scene(scene, out, resume=args.resume)
    except SceneError as exc:
        return _report_invalid(exc.problems)
    except Exception as exc:  # a failed run is reported in one line; -vv shows the traceback
        log.debug("run failed", exc_info=True)
        print(f"run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    for w in results.get("warnings", []):
        log.warning(w)
    if not args.quiet:
        print(f"wrote {out / 'results.json'}")
    return 0


def cmd_demo(args) -> int:
    available = demos()
    if args.list or not args.name:
        for name in available:
            print(name)
        return 0
    if args.name not in available:
        print(f"invalid: unknown demo {args.name!r}; available: {', '.join(available)}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("out") / f"demo-{args.name}"
    try:
        module = load_demo(available[args.name])
        module.run(out=out, smoke=args.smoke, overrides=args.overrides)
    except SceneError as exc:
        return _report_invalid(exc.problems)
    except Exception as exc:
        log.debug("demo failed", exc_info=True)
        print(f"demo {args.name} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"demo {args.name} wrote {out}")
    return 0


def log_level(verbose: int, quiet: bool) -> int:
    """The logging level of ``-q`` / (none) / ``-v`` / ``-vv``."""
    if quiet:
        return logging.ERROR
    return [logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)]


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=log_level(args.verbose, args.quiet), format="%(levelname)s %(name)s: %(message)s")
    if args.verbose < 2:
        # numba's compiler is chatty at INFO
        logging.getLogger("numba").setLevel(logging.WARNING)
    return {"run": cmd_run, "check": cmd_check, "demo": cmd_demo}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
