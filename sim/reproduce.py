"""`jaxretrieve reproduce [--quick] --out DIR`: the reproduction report (issue 13, item 5).

The report runs the paper's experiments (task level, OMPL motion, Table III's simulated
execution) and writes DIR/README.md with the paper's Tables I-III beside ours, a claims table
and plots (`jaxretrieve._report` has the tables, rules and plots; this module adds Table III,
which needs the MJX executor of `sim/`, since `jaxretrieve/` never imports `sim/`).

Registered as a CLI plugin (`add_reproduce_command`); also `python -m sim.reproduce ...`.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from collections.abc import Callable, Sequence

__all__ = ["add_reproduce_command", "main", "run", "table3_from_sim"]


def table3_from_sim(config, log: Callable[[str], None]) -> tuple[list[dict] | None, str]:
    """Table III rows (`jaxretrieve.simulate/1`) from the MJX executor, or (None, why)."""
    try:
        from . import _table3  # noqa: F401  (the executor's entry point, once it exists)
    except ImportError:
        return None, "the MJX executor (sim/, issue 10) is not in this build"
    return _table3.run(config, log)


def run(args: argparse.Namespace) -> int:
    """Runs the report; user errors raise ValueError (the CLI prints one line, exit 2)."""
    from jaxretrieve._report import FULL, QUICK, check_out_dir, run_report

    check_out_dir(args.out)
    config = QUICK if args.quick else FULL
    changes = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.workers is not None:
        changes["workers"] = args.workers
    if changes:
        config = dataclasses.replace(config, **changes)
    argv = (
        getattr(args, "argv", None)
        or "jaxretrieve reproduce"
        + (" --quick" if args.quick else "")
        + f" --out {shlex.quote(str(args.out))}"
    )
    out = run_report(config, args.out, table3_provider=table3_from_sim, argv=argv)
    print(f"report written to {out}/README.md")
    return 0


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="report folder (created or replaced)")
    p.add_argument(
        "--quick", action="store_true", help="a smoke run with tiny instance counts (< 5 min)"
    )
    p.add_argument("--seed", type=int, default=None, help="scene seed (default 0)")
    p.add_argument("--workers", type=int, default=None, help="processes of the TAMP runs (2)")


def add_reproduce_command(subparsers) -> None:
    """Adds `reproduce` to a CLI's subparsers (`set_defaults(run=...)`)."""
    p = subparsers.add_parser(
        "reproduce", help="run the paper's experiments and write the reproduction report"
    )
    _add_arguments(p)
    p.set_defaults(run=run)


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m sim.reproduce [--quick] --out DIR`."""
    p = argparse.ArgumentParser(prog="python -m sim.reproduce")
    _add_arguments(p)
    args = p.parse_args(argv)
    args.argv = "python -m sim.reproduce " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    try:
        return run(args)
    except (ValueError, OSError) as exc:
        print(f"reproduce: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("reproduce: interrupted (the previous report, if any, is intact)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
