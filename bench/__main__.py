"""`python -m bench {tgraph,plan,scaling,generate,motion} [...]`: one entry point for every
benchmark, JSON lines out; the measured rows are kept in `bench/results/` (`--out`)."""

import sys


def main() -> int:
    names = {
        "tgraph": "bench.tgraph",
        "plan": "bench.plan",
        "scaling": "bench.scaling",
        "generate": "bench.generate",
        "motion": "bench.motion",
        "sim": "bench.sim",
        "optimal": "bench.optimal",
        "compare": "bench.compare",
        "vfh_variants": "bench.vfh_variants",
    }
    if len(sys.argv) < 2 or sys.argv[1] not in names:
        print(f"usage: python -m bench {{{','.join(names)}}} [options]  (-h for options)")
        return 2
    import importlib

    module = importlib.import_module(names[sys.argv[1]])
    return module.main(sys.argv[2:])


if __name__ == "__main__":
    sys.exit(main())
